"""Runs of many trials of the feedback loop, recorded so that a run can be resumed.

One module per job, each importing only those above it in this list:

- :mod:`~negfb_control.runs.config`: the settings (:class:`ExperimentConfig`) and the run's
  identity, and the resume check against ``config.json``;
- :mod:`~negfb_control.runs.draw`: the demonstrations each trial draws from the pool;
- :mod:`~negfb_control.runs.folder`: :class:`RunFolder`, the folder's file names, its trial
  states, the checks before a run writes, and the reader of ``cycles.jsonl``;
- :mod:`~negfb_control.runs.summary`: ``results.json``, ``timings.json`` and the printed table;
- :mod:`~negfb_control.runs.cluster`: a Dask scheduler, and local workers that end with
  their parent;
- :mod:`~negfb_control.runs.execute`: :func:`run_experiment` and :func:`run_trial`, in this
  process, in joblib workers or on Dask.

``negfb_control.ExperimentConfig`` and ``negfb_control.run_experiment`` (the names the
README's Python examples use) are these.
"""

__all__ = ["config", "draw", "folder", "summary", "cluster", "execute"]
