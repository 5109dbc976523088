"""`uav demo`: the thesis case study end to end on one machine, its metrics and its report."""
