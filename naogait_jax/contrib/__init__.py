"""Experimental, opt-in code that depends on JAX internals: the fused GPU kernel of the gait
evaluation (``fused``) and the jaxpr-to-lanes interpreter it is built with (``scalarize``).
Nothing else in the package imports it.
"""
