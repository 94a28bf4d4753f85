"""The controller's effective settings on ``controller/settings``: what ran, from the bag alone.

A ``std_msgs/String`` holding JSON, ``{"reference_time": t, "changed": [names],
"parameters": {name: value}}``: every parameter the controller declared, as it resolved them
at start-up (``changed`` empty) and again after each accepted change (``changed`` names what
the change set), at the reference time of the control step it took effect after [s].  The
topic is latched (transient local, ``qos.SETTINGS_QOS``), so a recorder or ``ros2 bag record``
that starts late still gets the start-up settings; the report reads the law and gains from it
instead of guessing from a parameter file, and lists every runtime change.
"""

import array
import json

from std_msgs.msg import String


def settings_message(parameters, reference_time, changed=()):
    """Return the String of ``{name: value}`` ``parameters`` at ``reference_time`` [s]."""
    return String(data=json.dumps({
        'reference_time': reference_time, 'changed': list(changed),
        'parameters': {name: list(value) if isinstance(value, (array.array, list, tuple))
                       else value for name, value in sorted(parameters.items())}}))


def decode_settings(text):
    """Return ``(reference_time, changed, parameters)`` of a settings message's text."""
    document = json.loads(text)
    return document['reference_time'], document['changed'], document['parameters']
