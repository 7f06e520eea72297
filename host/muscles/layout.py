"""The packed arrays the estimator's kernels share: muscle parameter columns, output fields and
flag bits (kernel.py and static_opt.py read them; estimator.py packs and unpacks)."""

# columns of the muscle parameter matrix
SIDE, R_ORIGIN, D_ORIGIN, R_INSERTION, H_INSERTION, F0, L0M, L0T, W, V0 = range(10)
N_PARAMS = 10

# fields of the output array
LMT, ARM, STRAIN, LM, COS, FT, VEL, ACT, LM_NORM, LT, ALPHA = range(11)
N_FIELDS = 11

# flag bits, as myoarm.host.muscles.flags.MuscleFlag
F_SATURATED = 1
F_INFEASIBLE = 2
F_RUPTURE = 4
F_SLACK = 8
