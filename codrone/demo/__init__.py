"""``codrone demo``: the whole stack flown in SITL, its processes, its report and plots."""
