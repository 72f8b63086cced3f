"""Test infrastructure shared by the test suite, the stress and soak runs and the benchmarks.

- :mod:`dmp_handover.testing.harness`: the one graph harness, with the same small API
  (``start``, ``step``/``spin_for``, ``publish``, ``collect``, ``call_trigger``, ``shutdown``)
  in process on a stepped simulated ``/clock``
  (:class:`~dmp_handover.testing.harness.SimHarness`, built on
  :func:`dmp_handover.orchestration.build_graph`) and one process per node
  (:class:`~dmp_handover.testing.harness.ProcessHarness`, built on
  :class:`~dmp_handover.orchestration.ProcessGraph`; ``tools/soak.py``).
- :mod:`dmp_handover.testing.stress`: :class:`~dmp_handover.testing.stress.SetpointMonitor`
  (the one definition of a safety violation), :class:`~dmp_handover.testing.stress.SimGraph`
  (a SimHarness with the inputs and faults of the robustness tests) and the adversarial stress
  run (``tools/stress.py``, ``make stress``).

Not imported by the package's library or nodes (test/test_import_graph.py checks it).
"""
