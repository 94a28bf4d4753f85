"""The paper and the controller: model, laws, references, estimation, the control loop.

Plain Python and numpy; nothing here imports rclpy or another layer of the package.
"""
