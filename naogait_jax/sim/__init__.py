"""Dynamic verification: the MuJoCo model of the NAO's lower body (``model``), the servo commands
that carry the planned load (``servo``), and batched rollouts with their walk metrics
(``rollout.simulate``; docs/simulation.md). ``layout`` reads the model's physics for both
backends, ``control_grid`` holds the planned walk on the 100 Hz grid, ``native`` rolls out with
``mujoco.rollout`` on the CPU, ``mjx`` with MJX or MuJoCo Warp on a GPU, and ``metrics`` reduces
the trajectories to ``SimMetrics`` and the "walks" verdict.
"""
