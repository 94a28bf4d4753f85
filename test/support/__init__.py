"""What the tests share: the DDS harness, the feeds they run as processes, and helpers.

- ``ros_harness``: domain ids, node processes, the in-process test node, shared-memory cleanup;
- ``paths``: the folders of the repository and the PYTHONPATH of a child process;
- ``nodes``: starting the package's nodes and the feeds, reading what they print;
- ``services``: parameter service calls from the test node;
- ``listener``: what the controller publishes, with receive times;
- ``fault_support``: a tape of topics with receive times, reaction times, diagnostics;
- ``law_checks``: random valid states, complex-step rates, tolerances;
- ``half_law``: a law of a few lines, registered in process or through an entry point;
- ``sensor_feed`` and ``float64_talker``: nodes that tests run as ``python -m support.<name>``.

Tests import from here and from the package only, never from another test module.
"""
