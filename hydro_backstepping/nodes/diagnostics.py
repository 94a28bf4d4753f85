"""The ``diagnostics`` topic: each node's health and counters, one convention for both nodes.

A ``diagnostic_msgs/DiagnosticArray`` with one DiagnosticStatus per node: the level, a message
in a few words and the values as KeyValue text.  A quantity with a unit carries it in its key,
``name [unit]`` (``achieved_rate [Hz]``, ``longest_tick [s]``); counts, flags and words have
none.  Floats are written to 7 significant digits, flags as ``true`` or ``false``, the rest
with ``str``.  Both nodes encode here and every reader (the trial's monitor, the report, the
tests) decodes here.
"""

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR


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
        The node's name, the status's ``name``.
    hardware_id : str
        What the node drives or simulates.
    level : bytes
        ``OK``, ``WARN`` or ``ERROR``.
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


def find_status(message, name):
    """Return the status of node ``name`` in a DiagnosticArray, or None."""
    return next((status for status in message.status if status.name == name), None)
