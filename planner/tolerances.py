"""Every numerical tolerance that decides an outcome, in one place (SI units: m, rad).

Solver options (Ipopt's own tolerances) stay with the solver that takes them; the
values here are the planner's decisions: whether a point is on the path, at a
joint limit, stationary, a minimum.
"""

# ---- the path ----------------------------------------------------------------------
TASK = 1e-9  # m|rad: a plan meets its path at every sample within this
START_ON_PATH = 1e-8  # m|rad: a candidate optimal start is on the path's first point
UNREACHABLE = 1e-6  # m|rad: a per-sample optimum this far from the path: the path is unreachable
PROJECTION = 1e-12  # m|rad: an optimiser start moved onto the task constraints is on them
FEASIBLE = 1e-9  # max |g| of a per-sample optimum Ipopt did not report as converged, still taken

# ---- joint limits --------------------------------------------------------------------
IN_LIMITS = 1e-9  # rad|m: q within [lower - tol, upper + tol] is within the limits
AT_LIMIT = 1e-7  # rad|m: q this close to a bound is held by it (active set, reports)
MULTIPLIER_SIGN = 1e-10  # a bound multiplier of the wrong sign beyond this releases the bound

# ---- obstacles -----------------------------------------------------------------------
TRAJECTORY_CLEARANCE = 5e-3  # m: the timed trajectory may pass this much inside the margin between samples

# ---- optimality ------------------------------------------------------------------------
NEWTON = 1e-11  # max-norm of the KKT residual that ends Newton's method
NEWTON_ACCEPT = 10 * NEWTON  # a sweep sample is converged below this
RESIDUAL = 1e-8  # relative stationarity residual a non-fallback sample must meet
TRACKING_RTOL = 1e-8  # tracked direct functions met, relative to max(1, |h_d|)
MINIMUM_RTOL = 1e-7  # reduced-Hessian eigenvalue zero within this times its largest |eigenvalue|
SAME_POINT = 1e-7  # rad|m: an optimiser result this close to Newton's point is that point
SAME_OPTIMUM_RTOL = 1e-6  # objective values this close (relative) are the same optimum
POLISH_DISTANCE = 1e-4  # rad|m: Newton's polish of an optimiser point must stay this close
STEP_RTOL = 1e-9  # a joint step above max_step (1 + this) breaks the bound
CYCLIC = 1e-6  # rad|m: a plan whose |q_N - q_0| is below this ends where it starts
CLEARANCE_ACTIVE = 1e-6  # m: a clearance row this close to its floor holds the sample
LEVEL_BOUND_FLOOR = 1e-12  # a level's optimum this small counts as this much for its relative slack
CLEARANCE_KEPT = 1e-4  # m: the clearance rows keep the margin plus this
CALIBRATION_WORTH = 1e-3  # m: a cover calibration round is solved where it relaxes some sample's row by this much
CLEAR_START_IPOPT = 1e-10  # Ipopt's tol for the constrained optimal start among obstacles
