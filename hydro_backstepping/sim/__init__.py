"""The true plant the controller does not know: physics, sensors, the offline closed loop.

Plain Python, numpy and numba; imports only :mod:`hydro_backstepping.core`.
"""
