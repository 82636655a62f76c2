"""g1stack.deploy: the realtime controller daemon.

Never imports torch or g1stack.train (a test enforces it); mujoco only through the hw_drivers sim backend.
"""
