"""The ``/diagnostics`` topic: each node's health and counters, as ``diagnostic_updater`` writes.

A ``diagnostic_msgs/DiagnosticArray`` on the absolute ``/diagnostics`` (where the aggregator,
rqt_robot_monitor and Foxglove look, whatever the nodes' namespace) with one DiagnosticStatus
per node and task, named ``"<fully qualified node name>: <task>"`` (``/hydraulic_plant: rig``),
its ``hardware_id`` set (``none`` for what drives no device, as diagnostic_updater asks), the
level, a message in a few words and the values as KeyValue text.  The levels mean what the
convention says: OK working as intended; WARN working, degraded (a safe state the node chose,
late data, the rate not held); ERROR not doing its job (the physics stopped, the controller
holding at 0 N on missing or invalid sensors); STALE nothing current to judge by (no sensor
sample yet, the lockstep clock silent).  ``config/diagnostic_aggregator.yaml`` groups them.

A quantity with a unit carries it in its key, ``name [unit]`` (``achieved_rate [Hz]``,
``longest_tick [s]``); counts, flags and words have none.  Floats are written to 7 significant
digits, flags as ``true`` or ``false``, the rest with ``str``.  Both nodes encode here and every
reader (the trial's monitor, the report, the tests) decodes here; :func:`status_node` also
reads the bare node names of older bags.
"""

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

OK, WARN, ERROR, STALE = (DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR,
                          DiagnosticStatus.STALE)
LEVEL_NAMES = {OK: 'OK', WARN: 'WARN', ERROR: 'ERROR', STALE: 'STALE'}
NO_HARDWARE = 'none'  # diagnostic_updater's hardware_id for what drives no device


def status_name(node, task):
    """Return the status name ``"<fully qualified node name>: <task>"`` of ``node``'s task."""
    return f'{node.get_fully_qualified_name()}: {task}'


def status_node(name):
    """Return the node's name (without namespace) of a status name, new or bare."""
    return name.split(': ', 1)[0].rsplit('/', 1)[-1]


def value_text(value):
    """Return a diagnostics value as text: floats to 7 digits, flags lower case."""
    if isinstance(value, float):
        return f'{value:.7g}'
    return str(value).lower() if isinstance(value, bool) else str(value)


def diagnostics_message(name, hardware_id, level, message, values, stamp):
    """Return the DiagnosticArray of one node's status.

    Parameters
    ----------
    name : str
        The status's name (:func:`status_name`).
    hardware_id : str
        What the node drives or simulates, ``NO_HARDWARE`` for none.
    level : bytes
        ``OK``, ``WARN``, ``ERROR`` or ``STALE``.
    message : str
        The node's state in a few words.
    values : dict
        ``{key: value}``, each value written by :func:`value_text`.
    stamp : builtin_interfaces.msg.Time
        The header's stamp.

    Returns
    -------
    diagnostic_msgs.msg.DiagnosticArray
    """
    status = DiagnosticStatus(
        level=level, name=name, message=message, hardware_id=hardware_id,
        values=[KeyValue(key=key, value=value_text(value)) for key, value in values.items()])
    array = DiagnosticArray(status=[status])
    array.header.stamp = stamp
    return array


def decode_values(status):
    """Return the values of a DiagnosticStatus as ``{key: text}``.

    ``status`` is any DiagnosticStatus: an rclpy message or one deserialized by rosbags.
    """
    return {item.key: item.value for item in status.values}


def find_status(message, node):
    """Return the status of node ``node`` (a name without namespace) in a DiagnosticArray."""
    return next((status for status in message.status if status_node(status.name) == node),
                None)  # None: the node has no status in it
