"""Test infrastructure shared by the test suite, the stress and soak runs and the benchmarks.

- :mod:`dmp_handover.testing.stress`: :class:`~dmp_handover.testing.stress.SetpointMonitor`
  (the one definition of a safety violation), :class:`~dmp_handover.testing.stress.SimGraph`
  (the graph in one process on a test-driven clock, built by
  :func:`dmp_handover.orchestration.build_graph`) and the adversarial stress run
  (``tools/stress.py``, ``make stress``).

Not imported by the package's library or nodes (test/test_import_graph.py checks it).
"""
