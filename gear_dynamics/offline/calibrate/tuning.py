"""The calibration's tuning: windows, orders, noise floor, limits and steps (each with why)."""

from __future__ import annotations

#: Mesh periods per order-feature window, and the orders compared.
WINDOW_PERIODS = 16

ORDERS = 5

#: The global stage searches [p / SPREAD, p * SPREAD] of every starting value p.
SPREAD = 2.0

#: Standard errors are computed at least at this fraction of the signal's rms (a noise-free fit
#: would otherwise call every parameter determined): the tracker's floor, one owner.
from gear_dynamics.tracking.estimator import NOISE_FLOOR  # noqa: E402,F401

#: Relative standard error beyond which a parameter counts as not identified.
IDENTIFIABLE_REL_SE = 0.1

#: Beyond this relative standard error the data says next to nothing: the value stays at the
#: start (a weakly determined one keeps its best fit in the file, flagged all the same).
NO_INFORMATION_REL_SE = 1.0

#: Seconds at the start of a recording left out of the comparison (the start transient, when a
#: candidate's equilibrium differs from the recorded start state).
DEFAULT_SKIP = 0.05

#: A window is in contact when the measured signal stays beyond b (1 + CONTACT_MARGIN).
CONTACT_MARGIN = 0.02

#: Windows left out after one that is not in contact or not smooth (its transient).
GUARD_WINDOWS = 2

#: A window responds smoothly when d(signal)/d(log p) stays below this times its largest value.
SENSITIVITY_LIMIT = 100.0

#: Parameters that set the model's time scale omega_n (the mean mesh stiffness).
TIME_SCALE_KEYS = ('khm1', 'khm2', 'khm_ref')

#: Sensitivities carried into a window after windows left out beyond this many times the
#: slopes a difference sees there grew through chaos: they restart there.
CHAOS_GROWTH = 10.0

#: Largest relative difference of a window's slopes over h and 10 h to count as smooth.
LINEARITY = 0.01

#: The global stage ranks candidates without their worst TRIM of the windows.
TRIM = 0.1

#: Most residuals of the time-domain stage (longer signals are decimated evenly).
MAX_TIME_POINTS = 200_000

#: A recording longer than this gets a time-compressed proxy for the global stage.
PROXY_SECONDS = 2.0

#: A Jacobian column below this fraction of the largest is a direction the data does not see.
BLIND = 1e-9

#: How the time domain's Jacobians are taken (:func:`calibrate`'s ``jacobian``).
JACOBIANS = ('exact', 'differences')

#: When the global stage runs (:func:`calibrate`'s ``search``): only where the least squares
#: from the start do not explain the signal, or always, first.
SEARCHES = ('fallback', 'first')

#: The least squares from the start are taken (no global stage) where the time domain's
#: residual is at most this fraction of the signal's rms (0.25 % of its energy). At the truth
#: it is the rig's noise (2^20-count encoders quantise a TE of 10 um rms to about 1 %); a wrong
#: basin (a resonance on the other side, the mesh harmonics out of phase) leaves the order of
#: the signal itself. A noisier rig, or a model that does not follow it, runs the global stage:
#: slower, never a worse fit.
LOCAL_FIT = 0.05

#: ``search='fallback'`` runs the global stage first anyway where it plans at most this many
#: times the least squares' model time (a long run-up's candidates run a 2 s proxy: 0.3x on
#: the 60 s run-up), the least squares first where it plans more (every candidate a run over
#: a rig's whole bag with a torque reversal: 8x on the 12 s rig bag).
LOCAL_FIRST = 2.0

#: The finite-difference step of each least-squares stage, in log-parameter.
FD_STEP = {'features': 1e-4, 'time': 1e-6}

#: The time stage stops at an accepted point where the full Gauss-Newton step (on the last
#: Jacobian) would move every parameter by less than this fraction of its standard error
#: (the residual's rms there, at least the noise floor): further steps only chase the noise.
STEP_TOL = 0.05

#: ... or within this fraction when the last accepted step was within STEP_TOL (it creeps).
ROUGH_STEP = 0.5
