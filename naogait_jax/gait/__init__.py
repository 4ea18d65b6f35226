"""The gait model: NAO constants, gait parameters, kinematics, trajectories, ZMP, dynamics and the
objectives of one gait, all jit/vmap/grad-able JAX (docs/gait_model.md).

``robot`` -> ``kinematics`` (D-H forward kinematics and analytic IK) -> ``trajectory`` (quintic
ankle and hip paths) -> ``plan`` (the whole walk, IK joint angles) -> ``zmp``, ``dynamics`` ->
``objectives`` (S, E, F_v and the constraint violation); ``problem`` turns it into the batch
function the optimisers minimise.
"""
