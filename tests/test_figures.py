"""What the figures show: axes labelled with quantity and unit, limits within the data."""
import pytest

from piezofmu.studies.sweep.plots import axis_label, sweep_figure


@pytest.mark.parametrize("key, label", [
    ("excitation.frequency_hz", "excitation frequency (Hz)"),
    ("contact.gap_m", "contact gap (m)"),
    ("contact.stick_velocity_m_per_s", "contact stick velocity (m/s)"),
    ("driving_beam.stiffness_n_per_m", "driving beam stiffness (N/m)"),
    ("piezo.resistance_ohm", "bimorph resistance (Ω)"),
    ("piezo.density_kg_per_m3", "bimorph density (kg/m³)"),
    ("contact.restitution", "contact restitution"),
])
def test_axis_label_names_quantity_and_unit(key, label):
    assert axis_label(key) == label


def rows_of(axes, power):
    (k1, v1), (k2, v2) = axes
    return [{"index": i * len(v2) + j, k1: a, k2: b, "error": None,
             "average_power_w": power(a, b), "impacts": 3}
            for i, a in enumerate(v1) for j, b in enumerate(v2)]


def test_heat_map_axes_stay_within_the_swept_range():
    axes = [("excitation.frequency_hz", [6.0, 7.5, 9.0]), ("piezo.resistance_ohm", [1e3, 1e4, 1e5])]
    fig, stem = sweep_figure(rows_of(axes, lambda f, r: f * r * 1e-9), axes)
    ax = fig.axes[0]
    assert stem == "sweep_heatmap"
    assert ax.get_xlim() == pytest.approx((6.0, 9.0))
    assert ax.get_ylim() == pytest.approx((1e3, 1e5))
    assert ax.get_yscale() == "log"            # evenly spaced in log
    assert ax.get_xlabel() == "excitation frequency (Hz)"
    assert ax.get_ylabel() == "bimorph resistance (Ω)"


def test_1d_sweep_labels_its_axis():
    axes = [("contact.gap_m", [0.5e-3, 1e-3, 1.5e-3])]
    rows = [{"index": i, "contact.gap_m": g, "error": None, "average_power_w": g,
             "impacts": 2} for i, g in enumerate(axes[0][1])]
    fig, stem = sweep_figure(rows, axes)
    assert stem == "sweep"
    assert fig.axes[1].get_xlabel() == "contact gap (m)"
    assert "contact gap (m)" in fig.axes[0].get_title()


# --- figures of a co-simulation result --------------------------------------------------

import numpy as np  # noqa: E402
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402

import piezofmu  # noqa: E402
from piezofmu.run import figures  # noqa: E402

BOUNCE = piezofmu.load_config(
    __import__("pathlib").Path(__file__).resolve().parent.parent / "examples" / "model1_bounce.toml",
    {"simulation.stop_time_s": 0.3})


@pytest.fixture(scope="module")
def bounce(fmu_dir):
    return piezofmu.simulate(BOUNCE, fmu_dir=fmu_dir, progress=False)


def test_fine_bimorph_track_is_the_fmus_motion(fmu_dir, bounce):
    """Filled in between the 0.5 ms rows, the track matches the FMU's own record at 50 us."""
    fine = piezofmu.simulate(dict(BOUNCE, simulation={**BOUNCE["simulation"],
                                                      "output_interval_s": 5e-5}),
                             fmu_dir=fmu_dir, progress=False)
    t, z, zd = figures.fine_bimorph_track(bounce)
    period = 1 / 120.3
    assert np.max(np.diff(t)) <= period / figures.FINE_POINTS_PER_PERIOD * 1.0001
    coarse_rows = set(np.round(bounce.time / 1e-9).astype(int))
    key = {k: i for i, k in enumerate(np.round(fine.time / 1e-9).astype(int))
           if fine.timeseries["event"][i] == "output"}
    inside = [(i, key[k]) for i, k in enumerate(np.round(t / 1e-9).astype(int))
              if k in key and k not in coarse_rows]
    assert len(inside) > 200          # points between the coarse rows, on the fine grid
    mine, theirs = np.array(inside).T
    scale_z = np.max(np.abs(fine.timeseries["piezo.z"]))
    scale_v = np.max(np.abs(fine.timeseries["piezo.zdot"]))
    assert np.max(np.abs(z[mine] - fine.timeseries["piezo.z"][theirs])) < 1e-9 * scale_z
    assert np.max(np.abs(zd[mine] - fine.timeseries["piezo.zdot"][theirs])) < 1e-9 * scale_v


def test_phase_portrait_names_its_window(bounce):
    fig = figures.phase_portrait_figure(bounce, "model I")
    (line,) = fig.axes[0].get_lines()
    assert len(line.get_xdata()) > 2 * 64 * 120 / 7.96     # fine: >= 64 points per ringing
    assert fig.axes[0].get_title() == "model I: t = 0.0487 to 0.3 s"


def test_unwrapped_phase_keeps_a_cluster_around_zero_together():
    t = np.array([0.98, 0.99, 1.01, 2.02]) / 2.0            # f = 2 Hz
    np.testing.assert_allclose(figures.unwrapped_phase(t, 2.0), [-0.02, -0.01, 0.01, 0.02],
                               atol=1e-12)
    np.testing.assert_allclose(figures.unwrapped_phase(np.array([0.6, 0.7]), 1.0), [0.6, 0.7])


def test_impact_map_has_colour_bar_case_and_limits_around_its_points(bounce):
    fig = figures.impact_map_figure(bounce, 7.96)
    ax, bar = fig.axes
    assert bar.get_ylabel() == "impact time (s)"
    assert ax.get_title() == "bounce at 7.96 Hz: 4 impacts"
    phase = figures.unwrapped_phase(bounce.impacts["t"], 7.96)
    lo, hi = ax.get_xlim()
    assert lo < phase.min() and phase.max() < hi
    assert hi - lo <= 1.1 * (phase.max() - phase.min()) + 0.02


def test_tip_displacement_legend_is_beside_the_data(bounce):
    fig = figures.tip_displacements_figure({"model I": bounce})
    FigureCanvasAgg(fig).draw()
    ax = fig.axes[0]
    assert ax.get_legend().get_window_extent().x0 >= ax.get_window_extent().x1


def test_case_name_of_a_run_without_one_base_frequency():
    class Run:
        config = {"contact": {"mode": "bounce"},
                  "excitation": {"kind": "chirp", "frequency_hz": None}}
    assert figures.case_name(Run()) == "bounce, chirp base motion"
    Run.config = {"contact": {"mode": "pluck"}, "excitation": {"kind": "sine", "frequency_hz": 7.0}}
    assert figures.case_name(Run()) == "pluck at 7 Hz"


def test_one_base_frequency_rule_for_window_figures_and_plot():
    """run.excitation.sine_frequency / sine_period decide "the sine frequency, or none" for
    the statistics window (simulation), the figures and Result.plot: a value left in
    frequency_hz under another kind is not a base frequency."""
    from piezofmu.run.excitation import sine_frequency, sine_period
    from piezofmu.run.simulation import _base_period
    sine = {"excitation": {"kind": "sine", "frequency_hz": 8.0}}
    chirp = {"excitation": {"kind": "chirp", "frequency_hz": 8.0}}
    assert sine_frequency(sine) == 8.0 and sine_period(sine) == 0.125
    assert sine_frequency({"excitation": {"frequency_hz": 8.0}}) == 8.0     # default kind
    assert sine_frequency(chirp) is None and sine_period(chirp) is None
    assert sine_frequency(None) is None and sine_frequency({}) is None
    assert _base_period(sine) == 0.125 and _base_period(chirp) == 1.0


def test_result_plot_draws_the_impact_map_of_a_sine_only(monkeypatch, tmp_path):
    """Result.plot takes the base frequency from the one rule: a frequency_hz left under
    another kind draws no impact map (it used to)."""
    from piezofmu.run.result import Result
    drawn = []
    for name in ("tip_displacements", "voltage_power", "phase_portrait"):
        monkeypatch.setattr(figures, name, lambda *args, **kwargs: [])
    monkeypatch.setattr(figures, "impact_map",
                        lambda result, frequency, out: drawn.append(frequency) or [])

    class Run:
        out_dir = None
    for kind, expected in (("sine", [8.0]), ("chirp", [])):
        drawn.clear()
        Run.config = {"contact": {"mode": "bounce"},
                      "excitation": {"kind": kind, "frequency_hz": 8.0}}
        Result.plot(Run(), tmp_path)
        assert drawn == expected
