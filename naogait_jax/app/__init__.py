"""The application: the main job's command line (``cli``), the results folder (``io``), figures
(``plots``, ``sim_plots``), the simulated verdict of a run (``verify``) and the model-error sweep
(``sensitivity``). It composes the library; nothing below imports it.
"""
