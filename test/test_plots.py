"""The figures say what they show: units, colour scales, legends, labels (no rclpy needed).

Each figure is captured at ``savefig`` and its axes inspected: what a person reading the PNG
would look for.
"""

from types import SimpleNamespace

import matplotlib

matplotlib.use('Agg')

from matplotlib.figure import Figure  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from gear_dynamics import offline  # noqa: E402
from gear_dynamics.cli import main as cli  # noqa: E402
from gear_dynamics.model.params import PhysicalParams
from gear_dynamics.offline import plots as recording_plots  # noqa: E402
from gear_dynamics.offline.runup import run_up, RunupProfile  # noqa: E402
from gear_dynamics.study import plots  # noqa: E402
from gear_dynamics.study.reproduce import plot_map  # noqa: E402

RPM = 2 * np.pi / 60


def _seen(fig):
    """What a reader of the saved figure sees, per axes (read at save time: some are cleared)."""
    fig.canvas.draw()
    return [SimpleNamespace(
        xlabel=ax.get_xlabel(), ylabel=ax.get_ylabel(), xlim=ax.get_xlim(),
        legend=[t.get_text() for t in ax.get_legend().get_texts()] if ax.get_legend() else [],
        texts=[t.get_text() for t in ax.texts]) for ax in fig.axes]


@pytest.fixture
def figures(monkeypatch):
    """What every saved figure shows, in order (nothing is written)."""
    saved = []
    monkeypatch.setattr(Figure, 'savefig', lambda self, *a, **k: saved.append(_seen(self)))
    return saved


@pytest.fixture(scope='module')
def runup_bag(tmp_path_factory):
    """A short run-up, 2400 -> 2700 rpm in 0.6 s, recorded as the node records."""
    from gear_dynamics.bag.writer import DefinitionNotFound, message_definition
    try:
        message_definition('std_msgs/msg/Float64')
    except (DefinitionNotFound, OSError):
        pytest.skip('a recording needs the installed .msg definitions (ROS interface packages)')
    d = tmp_path_factory.mktemp('runup')
    profile = RunupProfile(2400 * RPM, 2700 * RPM, 500 * RPM, dwell=0.1)
    return run_up(PhysicalParams(), profile, str(d), t0=1000.0)


def test_a_runup_is_drawn_in_rpm_with_a_campbell_colour_bar(runup_bag, figures, tmp_path):
    assert cli(['analyze', runup_bag, '--plot', str(tmp_path / 'a.png'), '--unit', 'rpm']) == 0
    axes = figures[-1]
    assert len(axes) == 5                              # four panels and the colour bar
    assert 'dB' in axes[-1].ylabel
    campbell, amplitude, orders = axes[1], axes[2], axes[3]
    for ax in (campbell, amplitude, orders):
        assert ax.xlabel == 'pinion speed (rpm)'
    lo, hi = orders.xlim
    assert 2350 < lo < 2450 and 2650 < hi < 2750        # rpm, not rad/s


def test_a_constant_speed_axis_reads_as_the_speed_itself():
    fig = Figure()
    ax = fig.add_subplot()
    ax.plot([392.7] * 5, [1, 2, 3, 4, 5])
    recording_plots.speed_axis(ax, [392.7] * 5, 'rad/s')
    fig.canvas.draw()
    assert not ax.xaxis.get_major_formatter().get_offset()
    lo, hi = ax.get_xlim()
    assert lo < 392.7 < hi and hi - lo == pytest.approx(0.02 * 392.7)


def test_an_order_cut_is_broken_where_the_speed_jumps():
    x, y = recording_plots.broken_at_jumps([300.0, 300.5, 301.0, 450.0, 450.2], np.arange(5.0))
    assert np.isnan(x[3]) and np.isnan(y[3])            # no line from 301 to 450 rad/s
    assert np.count_nonzero(np.isnan(x)) == 1
    x, _ = recording_plots.broken_at_jumps(np.linspace(200, 500, 50), np.ones(50))  # run-up
    assert not np.isnan(x).any()


def test_the_comparison_legend_names_the_recordings(figures, tmp_path):
    result = {'speed_rad_s': [300.0, 310.0], 'orders': {
        '1': {'a_m': [1e-6, 2e-6], 'b_m': [1.1e-6, 2.1e-6]},
        'A': {'a_m': [5e-6, 6e-6], 'b_m': [5.5e-6, 6.5e-6]}}}
    offline.plot_comparison(result, ('rig_run', 'twin_run'), str(tmp_path / 'c.png'), 'rpm')
    texts = [t for ax in figures[-1] for t in ax.legend]
    assert 'peak-to-peak: rig_run' in texts and 'order 1: twin_run' in texts
    assert not any('(A)' in t for t in texts)
    assert figures[-1][1].xlabel == 'pinion speed (rpm)'


def test_the_continuation_legend_says_what_dashed_means(figures, tmp_path):
    pts = [SimpleNamespace(value=w, A=1.0 + w, stable=w < 1.0, period_n=1)
           for w in np.linspace(0.9, 1.1, 9)]
    branch = SimpleNamespace(key='omega_h', points=pts, bifurcations=[])
    plots.save_branches(str(tmp_path / 'b.png'), [branch])
    ax = figures[-1][0]
    assert 'stable' in ax.legend and 'unstable' in ax.legend
    assert ax.xlabel == plots.OMEGA_H_LABEL and 'mesh frequency' in plots.OMEGA_H_LABEL


def test_the_regime_map_labels_its_contours(figures, tmp_path):
    w, v = np.linspace(0.5, 1.5, 6), np.linspace(0.5, 2.0, 5)
    m = {'omegas': w, 'values': v, 'regime': np.zeros((5, 6), int),
         'A': np.add.outer(v, w)}
    plot_map(m, 'k_hm1', str(tmp_path / 'm.png'), 'map')
    ax = figures[-1][0]
    assert any(t.startswith('A=') for t in ax.texts)
    assert 'mesh frequency' in ax.xlabel
