"""Real-arm backends: Gymnasium envs for a Franka (franky) and a UR arm (ur_rtde), with OpenCV cameras.

The hardware libraries are optional (``pip install "sb3-silri[robots]"``) and imported only when an env is made.
"""
