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
TOLERANCE_ACTIVE = 1e-8  # m|rad: a tolerance bound this close to its limit holds the sample
TOLERANCE_ACTIVE_OPTIMISER = 1e-6  # m|rad: the same for the per-sample optimiser's point (Ipopt stops inside)
TRAJECTORY_REGION = 1e-3  # m|rad: between samples the region may be left by this, or by the exact rows' chordal error
IN_REGION = 1e-9  # m|rad: a sample this far outside its tolerance region at most is inside it
CLEARANCE_ACTIVE = 1e-6  # m: a clearance row this close to its floor holds the sample
LEVEL_BOUND_FLOOR = 1e-12  # a level's optimum this small counts as this much for its relative slack
CLEARANCE_KEPT = 1e-4  # m: the clearance rows keep the margin plus this
CALIBRATION_WORTH = 1e-3  # m: a cover calibration round is solved where it relaxes some sample's row by this much
CLEAR_START_IPOPT = 1e-10  # Ipopt's tol for the constrained optimal start among obstacles

# ---- defaults of task-file keys ------------------------------------------------------------
DEFAULT_START_TOLERANCE = 1e-6  # m|rad: initial.tolerance, how far a given start may be from the path
DEFAULT_SLACK = 1e-6  # redundancy.slack: relative rise of a higher level's optimum a lower level may cost
DEFAULT_SMOOTHNESS = 1e-3  # redundancy.smoothness: the weight of sum |dq/ds|^2 (a cost weight, not a tolerance)

# ---- the path and time ----------------------------------------------------------------------
CLOSED_PATH = 1e-9  # m|rad: a path whose last task values are this close to its first is closed
SAME_TIME = 1e-9  # s: times this close are the same instant (grids, ends of time laws)
VERIFY_RTOL = 1e-3  # a timed trajectory may use its limits up to 1 + this before it is re-solved
FEED_RTOL = 1e-2  # a stretch whose TCP speed is this much below the feed is slowed by a limit (a note)
DURATION = 1e-3  # s: a time law meets timing.duration within this
AXIS_ALIGNED = 1e-9  # |cos| of a joint axis this close to 1 is along a coordinate axis

# ---- geometry and clearance -----------------------------------------------------------------
CLEARANCE_SOFTNESS = 1e-3  # m: softness of the smooth minimum that stands for a configuration's clearance rows
AXIS_SPHERES_INSIDE = 0.008  # m: the spheres along a capsule's axis lie this far inside its surface
ROW_RELAX_SPARE = 1e-3  # m: a relaxed cover row sits this much below its value at the held configuration
GJK = 1e-10  # coal's GJK tolerance on every distance (a witness point normal's error is ~GJK / distance)
EXACT_SPARE = 1e-6  # m: a sample polished on the exact distance keeps the margin plus this
EXACT_NEWTON = 1e-9  # max-norm of the KKT residual on the exact distance (its gradient's precision, GJK / distance)
EXACT_SLACK = 1e-5  # m: a held sample this close to the margin on the exact distance is not polished
BOUND_SKIP = 1e-3  # m: a pair whose lower bound is this far above the best is not measured exactly
SMALLEST_SPHERE = 1e-6  # m: a cover sphere's smallest radius
KMEANS_MOVED = 1e-6  # m: k-means of a mesh surface has converged when no centre moves more
NODE_EXTRA_MARGIN = 1e-3  # m: a swept node must keep the margin plus this (exact clearance, self-collision too)
CLEARANCE_SPARE = 1e-3  # m: in an obstacle, the per-sample optimum may come this much deeper than q_prev

# ---- optimality and the searches ------------------------------------------------------------
GRADIENT_FLOOR = 1e-8  # relative: the stationarity residual's denominator is at least this times 1 + |L|
SWEEP_CONVERGED = 1e-11  # max |[e; q_j - v]| of a converged node of the manifold sweep
ON_CURVE = 1e-8  # max |c| of a node the self-motion trace accepts; the trace ends before the first worse one
START_REACHED = 1e-10  # the optimal start's reach rows below this: near the path, the constraints take over
START_NEAR_BOUND = 1e-4  # rad|m: a start end point this close to a joint limit is polished by Ipopt
LM_DAMPING = 1e-3  # the start projection's initial Levenberg-Marquardt damping
LM_DAMPING_FLOOR = 1e-15  # its smallest damping
LM_DAMPING_OFFSET = 1e-9  # added to the trace that scales the damping (an all-zero Jacobian)
WEIGHT_RTOL = 1e-8  # reflected row weights at least this times the largest
DESCENT_RTOL = 1e-14  # a slope below -this x max(1, |L|) still descends
DECREASE_RTOL = 1e-12  # an objective this much below another (x max(1, |L|)) is lower
RANK_RTOL = 1e-9  # singular values below this times the largest span the null space
ARMIJO = 1e-4  # the sufficient-decrease constant of the start descent's line search
BEST_IN_COLUMN_RTOL = 1e-6  # batch summaries: plans this close to a column's best are marked best too
PIVOT_FLOOR = 1e-14  # relative to tr(A): the symbolic LDL^T's smallest pivot
KKT_REGULARISATION = 1e-8  # the per-sample Newton step's regularisation with a criterion
TRACKING_REGULARISATION = 1e-6  # and with tracked functions only

# ---- solver options (the planner's choices of Ipopt's own tolerances) -----------------------
SAMPLE_IPOPT = 1e-12  # the per-sample optimiser's Ipopt (and SQP) tolerances
NLP_IPOPT = 1e-10  # the window and whole-path NLPs' Ipopt tol
NLP_CONSTR_VIOL = 1e-11  # and constr_viol_tol
NLP_MU_INIT = 1e-6  # the whole-path NLP's initial barrier parameter (started next to its optimum)
NLP_WARM_PUSH = 1e-9  # Ipopt's warm-start bound pushes
JERK_IPOPT = 1e-6  # the jerk-limited time law's Ipopt tol (its objective: the duration, about 1 s)
WINDOW_MU_INIT = 1e-4  # the window NLP's initial barrier parameter (started at the continuation's jumps)

# ---- numerical guards (not decisions: keep expressions finite) ------------------------------
TINY = 1e-12  # a floor for norms and scales, and a regularisation of small systems
SQRT_GUARD = 1e-12  # added under a square root so that it and its derivative stay finite at 0
DIVISION_GUARD = 1e-300  # the smallest divisor
ACOS_CLAMP = 1e-15  # cosines clamped to [-1 + this, 1 - this] before acos
DET_FLOOR = 1e-16  # a determinant's floor before its square root
LOG_PLOT_FLOOR = 1e-17  # values below this are drawn at it on a log axis
MESH_EXTENT = 1e-9  # m: a mesh whose vertices span no more than this in every axis is degenerate
UNBOUNDED_SPEED = 1e12  # (1/s)^2: the bound on sd^2 a frame limit gives where the frame does not move

# ---- programs ---------------------------------------------------------------------------------
JOIN = 1e-6  # m|rad: consecutive Cartesian segments of a program meet within this
JOINT_MOVE_STEP = 0.01  # rad|m: a joint move is checked for clearance at least every this much of joint motion
JOINT_MOVE_SEARCH_STEP = 0.04  # rad|m: the sampling-based planner's motions are checked this finely first
JOINT_MOVE_SLACK = 1e-4  # m: a joint move's configurations keep the margin less this (its ends are planned at it)
JOINT_MOVE_SIMPLIFY = 0.3  # s: OMPL's path simplification (shortcutting, smoothing) may take this long
