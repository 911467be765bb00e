"""``replay --plot DIR`` writes the figures: each PNG opens, has a sensible size and is not blank."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np
import pytest
import yaml

matplotlib.use("Agg")
import matplotlib.image as mpimg

from dov_align_ros.core.units import ARCSEC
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


@pytest.mark.slow
def test_plot_writes_every_figure_with_truth(tmp_path):
    bag = tmp_path / "bag"
    write_simulation(short_sim(), bag, "mcap", progress=False)
    plots = tmp_path / "plots"
    proc = run_cli("replay", bag, "--params-file", params(tmp_path), "--plot", plots)
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in plots.iterdir()) == sorted(FIGURES)
    for name in FIGURES:
        check_png(plots / name)


@pytest.mark.slow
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


@pytest.mark.slow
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


# ------------------------------------------------------------------------------------------------
# what the figures show (built in this process: offline.plots.figures)
def _replayed(tmp: Path, accel_z_sigma_ug: float = 0.0):
    from dov_align_ros.offline.replay import ReplayOptions, replay_bag
    from dov_align_ros.offline.report import resolve_truth

    bag = tmp / f"bag_z{accel_z_sigma_ug:g}"
    write_simulation(short_sim(), bag, "mcap", progress=False)
    p = tmp / f"params_z{accel_z_sigma_ug:g}.yaml"
    p.write_text(yaml.safe_dump({"/**": {"ros__parameters": {
        "coarse_s": 20.0, "fine_s": 20.0, "reuse_s": 10.0, "accel_bias_z_sigma_ug": accel_z_sigma_ug}}}))
    out = replay_bag(bag, ReplayOptions(params_file=str(p), history=True))
    return out, resolve_truth(bag, None, None, None)


def _figures(out, truth):
    from dov_align_ros.offline.plots import figures

    return figures(out.history, truth, out.reference_q_xyzw, "t", out.site[0])


def _lines(ax, label):
    return [ln for ln in ax.get_lines() if ln.get_label() == label]


@pytest.fixture(scope="module")
def replayed(tmp_path_factory):
    return _replayed(tmp_path_factory.mktemp("plots"))


def test_biases_have_truth_lines_and_no_panel_for_a_state_not_estimated(replayed):
    out, truth = replayed
    assert truth.accel_bias_ug == [100.0, 100.0, 0.0] and truth.gyro_bias_dph == [0.01, 0.01, 0.01]
    figs = _figures(out, truth)
    acc = figs["accel_bias.png"]
    assert [ax.get_ylabel() for ax in acc.axes] == ["x (ug)", "y (ug)"]  # z: prior 1-sigma 0
    assert "z not estimated" in acc.get_suptitle()
    for fig, want in ((acc, truth.accel_bias_ug), (figs["gyro_bias.png"], truth.gyro_bias_dph)):
        for k, ax in enumerate(fig.axes):
            (line,) = _lines(ax, "truth: simulated bias")
            assert line.get_ydata()[0] == pytest.approx(want[k])


@pytest.mark.slow
def test_every_accelerometer_axis_is_drawn_when_estimated(tmp_path):
    out, truth = _replayed(tmp_path, accel_z_sigma_ug=100.0)
    acc = _figures(out, truth)["accel_bias.png"]
    assert [ax.get_ylabel() for ax in acc.axes] == ["x (ug)", "y (ug)", "z (ug)"]
    assert "not estimated" not in acc.get_suptitle()


def test_fine_phase_on_its_own_axis_and_dov_share_as_truth(replayed):
    from dov_align_ros.core import theory

    out, truth = replayed
    fig = _figures(out, truth)["misalignment.png"]
    axes = np.array(fig.axes).reshape(3, 2)
    t = np.array([p.t_s for p in out.history])
    fine = [p.t_s for p in out.history if p.result.phase in ("fine", "done")]
    assert axes[0, 0].get_xlim() == pytest.approx((t[0], t[-1]))
    assert axes[0, 1].get_xlim() == pytest.approx((fine[0], fine[-1]))
    # phi_U: the coarse phase spans thousands of arcsec, the fine column only its own range
    phi_u = np.array([p.result.misalignment_rad[2] for p in out.history if p.result.phase == "fine"])
    lo, hi = axes[2, 1].get_ylim()
    assert hi - lo < np.ptp(axes[2, 0].get_ylim()) / 5
    assert lo <= phi_u.min() / ARCSEC and phi_u.max() / ARCSEC <= hi
    share = [-truth.xi_arcsec, truth.eta_arcsec]
    for r in range(2):
        (line,) = _lines(axes[r, 0], "truth: the DOV's share (eq. 60)")
        assert line.get_ydata()[0] == pytest.approx(share[r])
    heading = out.result.heading_estimator
    (up,) = _lines(axes[2, 1], "truth: the DOV's share (eq. 60)")
    from dov_align_ros.core.rotations import quat_to_dcm

    lat = np.radians(out.site[0])
    want = (theory.lsq_heading_misalignment_from_dov(quat_to_dcm(np.asarray(out.reference_q_xyzw)),
                                                     truth.eta_arcsec * ARCSEC, truth.xi_arcsec * ARCSEC, lat)
            if heading == "lsq" else theory.heading_change_from_dov(truth.eta_arcsec * ARCSEC, lat))
    assert up.get_ydata()[0] == pytest.approx(want / ARCSEC)


def test_phases_in_the_legend_and_bands_not_in_phase_colours(replayed):
    from matplotlib.colors import to_rgb

    from dov_align_ros.offline.plots import PHASE_COLORS

    out, truth = replayed
    figs = _figures(out, truth)
    for name in ("attitude.png", "misalignment.png", "dov.png"):
        texts = [t.get_text() for leg in figs[name].legends for t in leg.get_texts()]
        assert "coarse alignment" in texts and "fine alignment" in texts, (name, texts)
    greys = {to_rgb(c) for c in PHASE_COLORS.values()}
    assert all(len(set(g)) == 1 for g in greys)  # the phases are shaded in greys only
    for ax in figs["dov.png"].axes:
        bands = [c for c in ax.collections if c.get_array() is None and len(c.get_facecolor())]
        assert bands and all(len(set(np.round(c.get_facecolor()[0][:3], 3))) > 1 for c in bands)


def test_attitude_in_arcsec_against_the_reference(replayed):
    out, truth = replayed
    fig = _figures(out, truth)["attitude.png"]
    labels = [ax.get_ylabel() for ax in fig.axes]
    assert labels[0] == "pitch - reference (arcsec)" and all("(arcsec)" in s for s in labels)
    pitch = np.array([p.result.pitch_deg for p in out.history])
    ref_pitch = fig.get_suptitle().split("pitch ")[1].split(",")[0]
    line = next(ln for ln in fig.axes[0].get_lines() if ln.get_label() == "estimate")
    np.testing.assert_allclose(line.get_ydata(), (pitch - float(ref_pitch)) * 3600.0, atol=2e-3)


@pytest.mark.slow
def test_base_motion_shows_the_bump_found_beside_the_bump_made(tmp_path):
    """base_motion.png: the bump the alignment found (solid) within a second of the one the simulator
    made (dashed truth); on a swaying base the truth's RMS rotation beside the measured one; a still base
    with no bump or truth lines at all."""
    from dov_align_ros.offline.replay import ReplayOptions, replay_bag
    from dov_align_ros.offline.report import resolve_truth
    from imu_sim_ros.config import load_sim_config
    from support import short_sim_dict

    def sim_dict(motion):
        data = short_sim_dict(duration_s=60.0, rest_s=10.0, move_deg=600.0, move_s=50.0)
        if motion:
            data["motion"] = motion
        return data
    cases = {"bumped": {"bumps": [{"time_s": 35.0, "duration_s": 0.5, "rotation_arcsec": [30.0, 0.0, 0.0]}]},
             "swaying": {"sway": [{"axis": "pitch", "amplitude_deg": 0.01, "period_s": 8.0}]},
             "still": None}
    p = tmp_path / "params.yaml"
    p.write_text(yaml.safe_dump({"/**": {"ros__parameters": {"coarse_s": 20.0, "fine_s": 40.0,
                                                             "reuse_s": 0.0}}}))
    labels = {}
    for name, motion in cases.items():
        bag = tmp_path / name
        write_simulation(Simulator(load_sim_config(sim_dict(motion))), bag, "mcap", progress=False)
        out = replay_bag(bag, ReplayOptions(params_file=str(p), history=True))
        fig = _figures(out, resolve_truth(bag, None, None, None))["base_motion.png"]
        labels[name] = {ln.get_label(): ln for ax in fig.axes for ln in ax.get_lines()}
        assert [ax.get_ylabel() for ax in fig.axes] == ["arcsec", "arcsec"]
    b, w, s = labels["bumped"], labels["swaying"], labels["still"]
    found = [ln for lab, ln in b.items() if lab.startswith("bump found")]
    made = [ln for lab, ln in b.items() if lab.startswith("bump made")]
    assert found and made, list(b)
    assert abs(found[0].get_xdata()[0] - made[0].get_xdata()[0]) < 1.0
    assert "truth RMS" not in b  # the truth's RMS holds the bump's lasting offset
    measured, truth_rms = w["rotation RMS"].get_ydata()[-1], w["truth RMS"].get_ydata()[0]
    assert abs(measured - truth_rms) < 0.15 * truth_rms, (measured, truth_rms)  # 25.5" for a 36" sway
    assert not any(lab.startswith(("bump", "truth")) for lab in s)
    assert "rotation RMS" in s and "peak rotation" in s
