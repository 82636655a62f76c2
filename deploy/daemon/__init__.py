"""The deploy daemon: backend + PolicyRuntime + SafetyLayer + state machine + loops + control API + telemetry.

``Daemon`` (``lifecycle``) is one run: ``start()``, ``wait()`` (or ``run()`` for both), ``stop()``/``shutdown()``;
its module docstring gives the start-up order and every exit path, each of which ends in the damping command.

Modules, one responsibility each:

============== ===================================================================================================
``lifecycle``  ``Daemon``: assembles the parts, starts them in order, watches the writer, shuts down into damping
``building``   the backend and the policy the config names, built before anything moves
``session``    the session folder: its default path, the free-space check, ``config.yaml``
``standing``   the STAND pose (``stand_pose``) and the builtin standing policy (``write_standing_policy``)
``ops``        the control API's operations, and the ones the policy tick runs for the daemon
``reports``    ``ctl status`` and the metadata of every blackbox dump and journal segment
``errors``     ``DaemonError``
============== ===================================================================================================
"""

from g1stack.deploy.daemon.errors import DaemonError
from g1stack.deploy.daemon.lifecycle import Daemon
from g1stack.deploy.daemon.standing import DEFAULT_CONTROL_DT, stand_pose, write_standing_policy

__all__ = ["DEFAULT_CONTROL_DT", "Daemon", "DaemonError", "stand_pose", "write_standing_policy"]
