"""``python -m formation_drake.movie``: formation_drake/cli/movie.py."""
