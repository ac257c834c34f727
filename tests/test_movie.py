"""The run's movie (report/movie_render.py, `python -m formation_drake.movie`): MP4 and GIF."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from formation_drake.errors import UserError
from formation_drake.report import movie_render as movie


def _run_folder(path: Path, duration: float = 2.0, n: int = 3) -> Path:
    """A run folder with a hand-made log: robots driving along +x in a column."""
    t = np.arange(0.0, duration + 1e-9, 0.01)
    state = np.zeros((t.size, n, 5))
    state[:, :, 0] = t[:, None]
    state[:, :, 1] = np.arange(n)[None, :]
    state[:, :, 3] = 1.0
    ref = state.copy()
    ref[:, :, 0] += 0.1
    leader = np.stack([t + 0.5, np.full_like(t, 1.0), np.zeros_like(t)], axis=1)
    path.mkdir(parents=True, exist_ok=True)
    np.savez(path / "log.npz", t=t, state=state, reference=ref, leader=leader)
    (path / "metrics.json").write_text(
        json.dumps({"scenario": "hand_made", "controller": "fsmc", "plant": "wheeled"})
    )
    return path


def test_frame_times_are_real_time_or_capped() -> None:
    t = np.linspace(0.0, 2.0, 201)
    assert len(movie.frame_times(t, fps=10)) == 21  # 0, 0.1, ..., 2.0 s
    capped = movie.frame_times(np.linspace(0.0, 30.0, 10), fps=20, max_frames=50)
    assert len(capped) == 50 and capped[0] == 0.0 and capped[-1] == 30.0


@pytest.mark.slow
def test_movie_has_one_frame_per_tick_at_its_size_and_a_gif(tmp_path: Path) -> None:
    import imageio_ffmpeg
    from PIL import Image

    run = _run_folder(tmp_path / "run")
    paths = movie.write_movie(run, fps=10, obstacles=[[1.0, 0.5, 0.1]])
    assert paths == [run / "movie.mp4", run / "movie.gif"]
    frames, seconds = imageio_ffmpeg.count_frames_and_secs(str(run / "movie.mp4"))
    assert frames == 21 and seconds == pytest.approx(2.1, abs=0.01)
    reader = imageio_ffmpeg.read_frames(str(run / "movie.mp4"))
    meta = next(reader)
    assert tuple(meta["size"]) == movie.SIZE and meta["fps"] == 10
    first = np.frombuffer(next(reader), np.uint8).reshape(movie.SIZE[1], movie.SIZE[0], 3)
    reader.close()
    # The first frame shows f1 in its red somewhere (the robots are drawn).
    red = (first[..., 0] > 180) & (first[..., 1] < 90) & (first[..., 2] < 90)
    assert red.sum() > 20
    with Image.open(run / "movie.gif") as gif:
        assert gif.size[0] == movie.GIF_WIDTH
        assert gif.n_frames == pytest.approx(2.1 * movie.GIF_FPS, abs=1)


def test_missing_ffmpeg_says_what_to_install(tmp_path: Path, monkeypatch) -> None:
    import builtins

    real_import = builtins.__import__

    def no_imageio(name, *args, **kwargs):
        if name == "imageio_ffmpeg":
            raise ImportError(name)
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_imageio)
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(UserError, match=r"no ffmpeg found; pip install imageio-ffmpeg"):
        movie.write_movie(_run_folder(tmp_path / "run"))


def test_movie_verb_on_a_folder_without_a_log_is_one_line_error(tmp_path: Path, capsys) -> None:
    from formation_drake.cli.movie import main

    assert main([str(tmp_path)]) != 0
    err = capsys.readouterr().err
    assert "no log.npz" in err and "Traceback" not in err


def test_run_movie_without_ffmpeg_fails_before_simulating(tmp_path: Path, monkeypatch) -> None:
    from formation_drake.cli.run import execute_run
    from formation_drake.scenario import load_scenario

    def missing() -> str:
        raise UserError(f"movie: no ffmpeg found; {movie.INSTALL_HINT}")

    monkeypatch.setattr(movie, "ffmpeg_exe", missing)
    with pytest.raises(UserError, match="imageio-ffmpeg"):
        execute_run(
            load_scenario("triangle_line"), tmp_path, meshcat=False, quiet=True, movie=True
        )
    assert not (tmp_path / "log.npz").exists()  # nothing was simulated
