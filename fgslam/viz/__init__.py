"""Inspection: the rerun bridge (``viz.recording``) and report figures (``viz.plots``).

Neither submodule is imported here: rerun and matplotlib load only when a recording or a figure
is asked for.
"""
