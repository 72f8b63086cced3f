"""The paper's experiment (Section IV) and figures, without ROS.

In dependency order (each module imports only those before it):

- :mod:`.metrics` (docs/metrics.md, pure numpy), :mod:`.variants` (the formulations and
  baselines), :mod:`.results` (the result rows), :mod:`.settings` (the DMP parameters,
  :class:`~.settings.DmpSettings`), :mod:`.plotting` (arrays to labelled PNG files);
- :mod:`.learn` (``dmp-handover learn``: a DMP YAML in ``lwr_base`` from one recorded hand);
- :mod:`.report` (summaries, claim checks, ``report.md``) and :mod:`.trial_figures` (the
  evaluation's Figs 6, 8-10 and a 3-D view, from driven paths);
- :mod:`.evaluate` (``dmp-handover evaluate``: learn from the demonstration, drive every
  formulation with each recording's observed hand, compare, sweep, write the report and
  figures);
- :mod:`.pairs` (the evaluation on real handovers, within and across pairs) and
  :mod:`.figures` (``dmp-handover figures``: Figs 1-6).
"""
