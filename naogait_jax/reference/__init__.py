"""The independent NumPy float64 oracle of the gait model (``gait``: one gait's plan and scores;
``kinematics``, ``paths``, ``dynamics``): plain loops, written apart from the JAX code, against
which the tests check it. It imports only ``naogait_jax.gait.robot``.
"""
