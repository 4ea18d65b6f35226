"""Dynamic verification: the MuJoCo model of the NAO's lower body (``model``), the servo commands
that carry the planned load (``servo``) and batched rollouts with their walk metrics, in native
MuJoCo on the CPU or MJX/Warp on a GPU (``rollout``; docs/simulation.md).
"""
