"""`python -m formation_drake.movie RUN_DIR`: a run's top-down movie (MP4 and GIF).

Reads the run folder's log.npz (and metrics.json for the title and the scenario's
obstacles) and writes movie.mp4 and movie.gif beside them (report/movie_render.py; needs an
ffmpeg: the imageio-ffmpeg package carries one). `run ... --movie` does the same at the
end of a run.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from formation_drake.errors import ArgumentParser, cli_entry, exit_process, help_epilog

EPILOG = """\
examples:
  python -m formation_drake.movie runs/triangle_curve-fsmc-20250101T120000Z
  python -m formation_drake.movie runs/grid_300-fsmc-... --fps 25 --no-gif
"""


def build_parser() -> argparse.ArgumentParser:
    """Command-line interface of `movie`."""
    from formation_drake.report.movie_render import FPS, MAX_FRAMES

    p = ArgumentParser(
        prog="python -m formation_drake.movie",
        description="Write a run's top-down movie (trails, time, scale) from its saved "
        "log as movie.mp4 and movie.gif in the run folder, for papers and slides.",
        epilog=help_epilog(EPILOG),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("run_dir", type=Path, help="a run folder written by `run` (has log.npz)")
    p.add_argument("--fps", type=int, default=FPS, help=f"frames per second (default {FPS})")
    p.add_argument(
        "--max-frames",
        type=int,
        default=MAX_FRAMES,
        help=f"at most this many frames; a longer run plays faster (default {MAX_FRAMES})",
    )
    p.add_argument("--no-gif", action="store_true", help="write movie.mp4 only")
    return p


@cli_entry
def main(argv: list[str] | None = None) -> int:
    """Entry point of `python -m formation_drake.movie`."""
    from formation_drake.errors import UserError
    from formation_drake.report.movie_render import write_movie

    args = build_parser().parse_args(argv)
    if args.fps <= 0 or args.max_frames < 2:
        raise UserError("--fps must be positive and --max-frames at least 2")
    for path in write_movie(args.run_dir, args.fps, args.max_frames, gif=not args.no_gif):
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    exit_process(main())
