"""The paper fit's score, and the fitted presets it documents."""

import json
import os

import pytest

from gear_dynamics.model.presets import PAPER_FIT, preset, read_paper
from gear_dynamics.model.validation import ParameterError
from gear_dynamics.study import paper_fit as F
from gear_dynamics.study.reproduce import PAPER

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_the_score_counts_reading_accuracies():
    paper = PAPER[6][0.5]               # ranges, jumps, max_A and where
    exact = {'none': paper['none'], 'double': paper['double'], 'jumps': paper['jumps'],
             'max_A': paper['max_A'], 'max_A_at': paper['max_A_at']}
    assert all(e == 0 for _, e in F.item_errors(exact, paper))
    moved = dict(exact, max_A_at=paper['max_A_at'] + 0.02, max_A=paper['max_A'] * 1.1,
                 jumps=[j + 0.04 for j in paper['jumps']])
    errs = dict(F.item_errors(moved, paper))
    assert errs['max_A_at'] == pytest.approx(1.0) and errs['max_A'] == pytest.approx(1.0)
    assert errs['jump 0.8'] == pytest.approx(2.0)
    gone = dict(exact, double=[], jumps=[])
    errs = dict(F.item_errors(gone, paper))
    assert errs['double [0.8, 0.91]'] == F.MISSING and errs['jump 0.97'] == F.MISSING


def test_the_stated_presets_score_as_documented():
    with open(os.path.join(ROOT, 'docs', 'figures', 'statements.json')) as f:
        results = json.load(f)
    table = {(r['figure'], float(v)): st for r in results for v, st in r['panels'].items()}
    assert F.score(table, F.LIGHT)[0] == pytest.approx(4.79, abs=0.005)
    assert F.score(table, F.HEAVY)[0] == pytest.approx(4.33, abs=0.005)


@pytest.mark.slow
@pytest.mark.parametrize('name, case, score, stated', [
    ('paper-light-fit', 'light', 3.92, 4.79), ('paper-heavy-fit', 'heavy', 3.42, 4.33)])
def test_the_fitted_presets_score_better_than_the_stated_ones(name, case, score, stated):
    k, z, b = PAPER_FIT[name]
    row = F.paper_fit([k], [z], bs=[b], omega_ns=('reference',), workers=2)[0]
    assert row[case] == pytest.approx(score, abs=0.005) and row[case] < stated
    fit = preset(name)
    assert (fit.k_1x, fit.zeta_h, fit.zeta_1h, fit.b) == (k, z, z * fit.k_1h, b)
    assert fit.f_1m == preset(name.removesuffix('-fit')).f_1m


def test_reproduce_draws_a_figure_with_the_fitted_preset(tmp_path, capsys):
    from gear_dynamics.cli import main
    assert main(['reproduce', '--figure', '2', '--fitted', '--out', str(tmp_path),
                 '--transient-periods', '60', '--periods', '20', '--no-progress']) == 0
    capsys.readouterr()
    result = json.loads((tmp_path / 'statements.json').read_text())[0]
    assert result['title'].endswith('(paper-light-fit)')
    assert (tmp_path / 'figure2.png').stat().st_size > 30000


def test_the_readings_of_what_the_paper_leaves_open():
    panel = preset('paper-light').replace(k_hm2=0.5)          # Figure 2a
    as_stated = read_paper(panel, 1.0, 0.05)
    assert (as_stated.k_hm1, as_stated.k_hm2, as_stated.b) == (1.0, 0.5, 1.0)
    assert as_stated.zeta_1h == pytest.approx(0.05 * panel.k_1h)
    # omega_n from the mean of the panel's flanks: the ratio stays, the mean becomes 1.
    mean = read_paper(panel, 1.0, 0.05, omega_n='mean')
    assert mean.k_hm2 / mean.k_hm1 == pytest.approx(0.5)
    assert 0.5 * (mean.k_hm1 + mean.k_hm2) == pytest.approx(1.0)
    assert read_paper(preset('paper-light'), 1.0, 0.05, omega_n='mean') == \
        read_paper(preset('paper-light'), 1.0, 0.05)          # symmetric flanks: the same
    assert read_paper(panel, 1.0, 0.05, b=2.0).b == 2.0
    with pytest.raises(ParameterError, match='omega_n'):
        read_paper(panel, 1.0, 0.05, omega_n='drive')


def test_paper_fit_refuses_an_unknown_reading(tmp_path, capsys):
    from gear_dynamics.cli import main
    assert main(['paper-fit', '--omega-n', 'drive', '--out', str(tmp_path)]) == 2
    assert 'reference and/or mean' in capsys.readouterr().err
