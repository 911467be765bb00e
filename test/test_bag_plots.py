"""``replay --plot DIR`` writes the figures: each PNG opens, has a sensible size and is not blank."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np
import yaml

matplotlib.use("Agg")
import matplotlib.image as mpimg

from dov_align_ros.offline.plots import FIGURES
from dov_align_ros.offline.writer import write_simulation
from imu_sim_ros.simulator import Simulator
from support import run_cli, short_sim
from synth import RecorderLayout, write_recorder_bag


def params(tmp: Path) -> Path:
    p = tmp / "params.yaml"
    short = {"coarse_s": 20.0, "fine_s": 20.0, "reuse_s": 10.0}
    p.write_text(yaml.safe_dump({"/**": {"ros__parameters": short}}))
    return p


def check_png(path: Path) -> np.ndarray:
    assert path.is_file(), path
    img = mpimg.imread(path)
    h, w = img.shape[:2]
    assert w >= 600 and h >= 300, (path.name, img.shape)
    rgb = img[..., :3]
    assert float(rgb.var()) > 0.0, f"{path.name} is blank"
    # more than a frame: a good share of the pixels differ from the background
    assert np.count_nonzero(np.any(rgb < 0.95, axis=-1)) > 0.02 * h * w, path.name
    return img


def test_plot_writes_every_figure_with_truth(tmp_path):
    bag = tmp_path / "bag"
    write_simulation(short_sim(), bag, "mcap", progress=False)
    plots = tmp_path / "plots"
    proc = run_cli("replay", bag, "--params-file", params(tmp_path), "--plot", plots)
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in plots.iterdir()) == sorted(FIGURES)
    for name in FIGURES:
        check_png(plots / name)


def test_plot_without_reference_and_with_eta_xi(tmp_path):
    sim = short_sim()
    write_recorder_bag(sim.blocks(), tmp_path / "noref", sim.truth, "sqlite3",
                       RecorderLayout(with_reference=False, extra_topics=False))
    plots = tmp_path / "plots"
    proc = run_cli("replay", tmp_path / "noref", "--params-file", params(tmp_path), "--plot", plots,
                   "--eta", "5", "--xi", "18")
    assert proc.returncode == 0, proc.stderr
    assert "no reference attitude" in proc.stderr and "no reference attitude" in proc.stdout
    for name in FIGURES:
        check_png(plots / name)


def test_plots_differ_between_runs(tmp_path):
    """The figures show data: two different seeds give different DOV figures."""
    imgs = []
    for seed in (1, 2):
        sim = Simulator(short_sim().cfg, seed=seed)
        bag = tmp_path / f"bag{seed}"
        write_simulation(sim, bag, "sqlite3", progress=False)
        proc = run_cli("replay", bag, "--params-file", params(tmp_path), "--plot", tmp_path / f"p{seed}")
        assert proc.returncode == 0, proc.stderr
        imgs.append(mpimg.imread(tmp_path / f"p{seed}" / "dov.png"))
    assert imgs[0].shape == imgs[1].shape
    assert not np.array_equal(imgs[0], imgs[1])
