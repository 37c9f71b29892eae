"""Named parameter sets: the paper's two load cases and the readings of what it leaves unstated.

``paper-light`` / ``paper-heavy`` are Section 3.1 / 3.2 as stated; the ``-fit`` variants are the
paper fit's best reading (:func:`read_paper`, scored in docs/REPRODUCTION.md).
"""

from __future__ import annotations

from gear_dynamics.model.params import DimensionlessParams
from gear_dynamics.model.validation import ParameterError


def one_mesh_damper(base: DimensionlessParams, k_ij: float,
                     zeta_h: float) -> DimensionlessParams:
    """``base`` with bearing stiffness k_ij and lambda damping zeta_h (zeta_ih = zeta_h k_ih)."""
    return base.replace(k_ij=k_ij, zeta_h=zeta_h, zeta_1h=zeta_h * base.k_1h,
                        zeta_2h=zeta_h * base.k_2h)


#: How :func:`read_paper` may read which stiffness defines omega_n: ``reference`` (the panel's
#: k_hm1, k_hm2 as stated, relative to the baseline flank: omega_n fixed) or ``mean`` (omega_n
#: from the mean of the panel's two flanks, as the paper's k_hm = (k_hm1 + k_hm2)/2: the stated
#: ratio kept, every other stated value relative to that omega_n).
OMEGA_N_READINGS = ('reference', 'mean')


def read_paper(base: DimensionlessParams, k_ij: float, zeta_h: float, *, b: float = 1.0,
               omega_n: str = 'reference') -> DimensionlessParams:
    """``base`` under one reading of what the paper leaves unstated.

    Parameters
    ----------
    base : DimensionlessParams
        A panel's stated set (its k_hm1 / k_hm2 set).
    k_ij, zeta_h : float
        Bearing stiffness and lambda-equation damping (zeta_ih = zeta_h k_ih: one mesh damper).
    b : float
        Dimensionless half backlash b / l: 1 when the length scale l is the half backlash
        (MODEL.md), else the paper's lengths (f_1m, F_e, A) are in another unit.
    omega_n : {'reference', 'mean'}
        Which stiffness defines omega_n (:data:`OMEGA_N_READINGS`).
    """
    if omega_n not in OMEGA_N_READINGS:
        raise ParameterError('omega_n', omega_n, ' or '.join(OMEGA_N_READINGS))
    p = one_mesh_damper(base, k_ij, zeta_h).replace(b=b)
    if omega_n == 'mean':
        m = 0.5 * (p.k_hm1 + p.k_hm2)
        p = p.replace(k_hm1=p.k_hm1 / m, k_hm2=p.k_hm2 / m)
    return p


#: The paper fit's best reading (k_ij, zeta_h, b) per load case, omega_n as stated
#: (``gear-dynamics paper-fit``, scored in docs/REPRODUCTION.md): light 3.92 reading accuracies
#: against 4.79 for the stated presets, heavy 3.42 (b = 0.5: the length scale is the whole
#: backlash) against 4.33. Neither reproduces the paper within its reading accuracy.
PAPER_FIT = {'paper-light-fit': (0.25, 0.025, 1.0), 'paper-heavy-fit': (1.0, 0.00625, 0.5)}

PRESETS: dict[str, DimensionlessParams] = {
    # Section 3.1: light load, f_1m = 0.25.
    'paper-light': DimensionlessParams(f_1m=0.25),
    # Section 3.2: heavy load, f_1m = 1.0; everything else as the light case.
    'paper-heavy': DimensionlessParams(f_1m=1.0),
}
PRESETS.update({
    name: read_paper(PRESETS[name.removesuffix('-fit')], k, z, b=b)
    for name, (k, z, b) in PAPER_FIT.items()})


def preset(name: str) -> DimensionlessParams:
    """Return a named preset (``paper-light``, ``paper-heavy``, or their ``-fit`` variants)."""
    try:
        return PRESETS[name]
    except KeyError:
        raise ParameterError('preset', name, 'one of ' + ', '.join(sorted(PRESETS))) from None

