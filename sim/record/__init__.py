"""Run folders: recorder.py writes them (events, telemetry, video.py's frames, summary), runfolder.py reads them,
report.py, html.py, plots.py and rerun_export.py show them.
May import planner, controller, perception, sim.physics and sim.world; never sim.sites (the same stage)."""
