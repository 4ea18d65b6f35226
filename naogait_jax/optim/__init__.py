"""Problem-agnostic optimisers of batch functions ``X (N, d) -> (F (N, m), violation (N,))``:
NSGA-II (``nsga2``, its operators in ``nsga2_ops``), gradient refinement of a front (``refine``),
the hybrid of the two (``hybrid``), evosax baselines (``es``), hypervolume and Pareto tools and
standard test problems. Nothing here imports the gait model.
"""
