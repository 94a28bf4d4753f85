"""The controller's effective settings on ``controller/settings``: what ran, from the bag alone.

A ``std_msgs/String`` holding JSON, ``{"reference_time": t, "changed": [names],
"parameters": {name: value}}``: every parameter the controller declared, as it resolved them
at start-up (``changed`` empty) and again after each accepted change (``changed`` names what
the change set), at the reference time of the control step it took effect after [s].  The
topic is latched (transient local, ``qos.SETTINGS_QOS``), so a recorder or ``ros2 bag record``
that starts late still gets the start-up settings; the report reads the law and gains from it
instead of guessing from a parameter file, and lists every runtime change.  The JSON is
standard: a value that is not a finite number (``pressure_range_high`` unknown: inf) is the
string ``"inf"``, ``"-inf"`` or ``"nan"``, which :func:`decode_settings` turns back.
"""

import array
import json
import math

from std_msgs.msg import String

NON_FINITE = {'inf': math.inf, '-inf': -math.inf, 'nan': math.nan}


def _encoded(value):
    if isinstance(value, (array.array, list, tuple)):
        return [_encoded(element) for element in value]
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)  # 'inf', '-inf', 'nan'
    return value


def _decoded(value):
    if isinstance(value, list):
        return [_decoded(element) for element in value]
    return NON_FINITE.get(value, value) if isinstance(value, str) else value


def settings_message(parameters, reference_time, changed=()):
    """Return the String of ``{name: value}`` ``parameters`` at ``reference_time`` [s]."""
    return String(data=json.dumps({
        'reference_time': reference_time, 'changed': list(changed),
        'parameters': {name: _encoded(value) for name, value in sorted(parameters.items())}},
        allow_nan=False))


def decode_settings(text):
    """Return ``(reference_time, changed, parameters)`` of a settings message's text."""
    document = json.loads(text)
    parameters = {name: _decoded(value) for name, value in document['parameters'].items()}
    return document['reference_time'], document['changed'], parameters
