"""``python -m formation_drake.movie ...``: the verb of cli/movie.py."""

from formation_drake.cli.movie import main
from formation_drake.errors import exit_process

exit_process(main())
