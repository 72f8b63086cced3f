"""The pieces of ``dmp-handover bench``: timing, the DMP core and its peers, the IK,
the ROS control loop, and the two pipelines (``evaluate``, ``demo``).

:func:`dmp_handover.bench.run_bench` runs them all and writes ``bench.json``; each module here
measures one group and returns plain dictionaries (times in the unit of the key).
"""
