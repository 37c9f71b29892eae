"""Calibration: fit the twin's gear set to a recording, with honest uncertainty.

The recording fixes the inputs: its events (commands, measured speed ramps, resets) drive the
model exactly as they drove the run, whatever the gear set, so the mesh phase of every sample is
known before any fit. For a rig's own bag the twin first follows its measured speed and torque
as sim_node would (:func:`rig_problem`), which gives the same events. A candidate gear set is
run through those events (:meth:`VirtualGearPair.replay`) and compared with the measured signal
in two stages:

1. **Global, on order features** (robust, wide basin): per window of ``WINDOW_PERIODS`` whole
   mesh periods, the amplitudes of mesh orders 1..``ORDERS`` (angle-domain projections on the
   known phase) and the peak-to-peak A on a log scale, and the window mean. Differential
   evolution over ``[p / SPREAD, p * SPREAD]`` of every parameter (the recorded set is one
   candidate), each generation's candidates on all workers, ranked without their worst
   ``TRIM`` of the windows (where a candidate is chaotic, its features are noise); then least
   squares on the same features from the best, without the windows that do not respond
   smoothly there.
2. **Time domain** (precise): the model's signal at the measured stamps minus the measurement,
   in the windows that stay in contact and respond smoothly and linearly to the parameters
   (where the response is chaotic, on a jump or in the amplifying transient after a rattle, a
   finite difference says nothing of the slope: those windows are left out and said).

The order of the stages (``search``): the global stage runs first where it is cheap against
the least squares (:func:`global_first`: a long run-up's proxy); where it is dear (every
candidate a run over a rig's whole bag) the least squares start from the starting values and
the global stage runs only where their time-domain residual is not the sensors' noise (more
than ``LOCAL_FIT`` of the signal's rms, or a lag-1 autocorrelation beyond
``WHITE_CORRELATION``), then the least squares again from its best.

Encoders measure the rotation TE with an unknown zero: it is removed over what is compared
(the time points; the median window for the features), never over the whole run, whose
chaotic windows would move it. Their zero also takes any common shift of lambda and b: the
half backlash is determined only by contact on both flanks (a torque reversal, back-side
impacts), and flagged otherwise.

The least squares are :func:`scipy.optimize.least_squares` in log-parameters (every fitted
quantity is positive; a step is relative). The order features' Jacobian is forward differences
whose columns run in parallel; the time domain's is exact along every key that has a
direction (:func:`gear_dynamics.model.sensitivity.parameter_direction`): the model's forward
sensitivities, carried beside the state through one run per worker
(:meth:`Problem.slopes`), restarted after a torque reversal or a chaotic stretch left out
(:attr:`Problem.restarts`); differenced along the others (``jacobian='differences'``: all).

Uncertainty: with J the Jacobian of the time-domain residual in log-parameters at the optimum,
``cov = s^2 (J^T J)^+`` with ``s^2 = max(RSS / (m - n), (NOISE_FLOOR * rms(signal))^2)``; the
standard error of a parameter is ``p sqrt(cov_jj)`` and the correlation matrix is cov scaled to
a unit diagonal. A parameter whose relative standard error exceeds ``IDENTIFIABLE_REL_SE`` is
**not identified**: the data does not determine it (the coast-flank stiffness without back
contact is the paper's own example). It is reported as such, held at its starting value, and
the others are fitted again without it. Samples are correlated in time, so the standard errors
are a lower bound when the residual is not white.


The package, a module a job (what can be fitted and its units is
:mod:`gear_dynamics.settings.fit_keys`, shared with the live tracker): ``tuning`` (the
numbers the stages run with), ``problem`` (the fit problem and its residuals), ``workers`` (model
runs in parallel), ``stages`` (global search, Jacobians, least squares), ``fit``
(:func:`calibrate`, the standard errors and the result).
"""

from gear_dynamics.offline.calibrate.fit import calibrate, CalibrationResult, ParameterFit
from gear_dynamics.offline.calibrate.problem import (
    model_channel,
    Problem,
    problem_for,
    problem_from,
    proxy_of,
    rig_problem,
    stage_residual,
    stage_target,
)
from gear_dynamics.offline.calibrate.stages import negligible_step, time_jacobian
from gear_dynamics.offline.calibrate.tuning import (
    DEFAULT_SKIP,
    IDENTIFIABLE_REL_SE,
    JACOBIANS,
    LOCAL_FIT,
    NOISE_FLOOR,
    PROXY_SECONDS,
    ROUGH_STEP,
    SEARCHES,
    STEP_TOL,
)
from gear_dynamics.offline.calibrate.workers import Evaluator, global_first, planned_seconds
from gear_dynamics.settings.fit_keys import (
    display_key,
    fit_keys,
    HOUSING_PREFIX,
    HOUSING_UNITS,
    key_unit,
    sensor_with,
    value_of,
    with_values,
)

__all__ = ['calibrate', 'CalibrationResult', 'DEFAULT_SKIP', 'display_key', 'Evaluator',
           'fit_keys', 'global_first', 'HOUSING_PREFIX', 'HOUSING_UNITS', 'IDENTIFIABLE_REL_SE',
           'JACOBIANS', 'key_unit', 'LOCAL_FIT', 'model_channel', 'negligible_step',
           'NOISE_FLOOR', 'ParameterFit', 'planned_seconds', 'Problem', 'problem_for',
           'problem_from', 'proxy_of', 'PROXY_SECONDS', 'rig_problem', 'ROUGH_STEP', 'SEARCHES',
           'sensor_with', 'stage_residual', 'stage_target', 'STEP_TOL', 'time_jacobian',
           'value_of', 'with_values']
