"""Integrator backstepping control of a proportional valve and hydraulic cylinder.

Four layers, imported in one direction only, ``core`` ← ``sim`` ← ``nodes`` ← ``tools``
(``test/test_layers.py`` checks it):

- :mod:`hydro_backstepping.core`: the paper and the controller, plain Python and numpy;
- :mod:`hydro_backstepping.sim`: the true plant, its sensors and the offline closed loop;
- :mod:`hydro_backstepping.nodes`: the ROS 2 nodes, thin adapters over the two layers below;
- :mod:`hydro_backstepping.tools`: trial runner, bag recorder, report and offline twin.
"""
