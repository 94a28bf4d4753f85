"""The paper and the controller: model, laws, references, estimation, the control loop.

Plain Python, numpy and numba (the compiled law); nothing here imports rclpy or another layer
of the package.
"""
