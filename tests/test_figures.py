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
