"""The paper's experiment (Section IV) and figures, without ROS.

:mod:`.metrics` (CONTRACTS.md §5, pure numpy), :mod:`.learn` (``dmp-handover learn``: a DMP
YAML in ``lwr_base`` from one recorded hand), :mod:`.evaluate` (``dmp-handover evaluate``:
learn from the demonstration, drive every formulation with each recording's observed hand,
compare, sweep), :mod:`.report` (summaries, claim checks, ``report.md``), :mod:`.figures`
(``dmp-handover figures``: Figs 1-6; the evaluation's Figs 6, 8-10 and a 3-D view) and
:mod:`.plotting` (arrays to labelled PNG files).
"""
