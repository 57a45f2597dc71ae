"""OpenSim 4.6's Static Optimization run live: the oracle of nmsim.static_optimization with
external loads and an actuator set (tests/test_external_loads.py, benchmarks/walking.py)."""

from __future__ import annotations

import time
from pathlib import Path


def opensim_so(model_file, reserves, external_loads, coordinates, out, t0, t1):
    """Run OpenSim's AnalyzeTool with a StaticOptimization (activation exponent 2, muscle
    physiology, every frame, coordinates filtered at 6 Hz) on ``model_file`` with the
    ForceSet file ``reserves`` added and the ExternalLoads ``external_loads``, over
    ``[t0, t1]`` s, into the new folder ``out`` (results ``so_StaticOptimization_*.sto``).
    Returns the tool's wall time, s."""
    import opensim as osim

    out = Path(out)
    out.mkdir()
    setup = out / "setup.xml"
    setup.write_text(f"""<?xml version="1.0" encoding="UTF-8"?>
<OpenSimDocument Version="30000"><AnalyzeTool name="so">
  <model_file>{model_file}</model_file>
  <replace_force_set>false</replace_force_set><force_set_files>{reserves}</force_set_files>
  <results_directory>{out}</results_directory><initial_time>{t0}</initial_time><final_time>{t1}</final_time>
  <solve_for_equilibrium_for_auxiliary_states>false</solve_for_equilibrium_for_auxiliary_states>
  <AnalysisSet name="Analyses"><objects><StaticOptimization name="StaticOptimization"><on>true</on>
    <start_time>{t0}</start_time><end_time>{t1}</end_time><step_interval>1</step_interval>
    <in_degrees>true</in_degrees><use_model_force_set>true</use_model_force_set>
    <activation_exponent>2</activation_exponent><use_muscle_physiology>true</use_muscle_physiology>
  </StaticOptimization></objects><groups/></AnalysisSet>
  <ControllerSet name="Controllers"><objects/><groups/></ControllerSet>
  <external_loads_file>{external_loads}</external_loads_file><states_file></states_file>
  <coordinates_file>{coordinates}</coordinates_file><speeds_file></speeds_file>
  <lowpass_cutoff_frequency_for_coordinates>6</lowpass_cutoff_frequency_for_coordinates>
</AnalyzeTool></OpenSimDocument>""")
    tool = osim.AnalyzeTool(str(setup))
    t = time.perf_counter()
    if not tool.run():
        raise RuntimeError(f"OpenSim's AnalyzeTool failed on {setup}")
    return time.perf_counter() - t
