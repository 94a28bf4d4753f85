"""The ``controller/status`` message: one control step's values, named in its layout.

A ``std_msgs/Float64MultiArray`` whose ``layout.dim[0].label`` holds the comma-separated names
of ``control_loop.STATUS_FIELDS`` and whose ``data`` holds one value per name.  The controller
encodes it here and every reader (the trial's monitor, the report, the tests) decodes it
here, by the names, so a reader never depends on the order of the fields.
"""

from hydro_backstepping.core.control_loop import STATUS_FIELDS
from hydro_backstepping.nodes import cdr


def status_template(fields=STATUS_FIELDS):
    """Return the status message's bytes template: ``pack(None, *values)``, one per field."""
    return cdr.float64_array_template(len(fields), ','.join(fields))


def field_names(message):
    """Return the field names a status message declares (an empty list for none).

    ``message`` is any Float64MultiArray: an rclpy message or one deserialized by rosbags.
    """
    return message.layout.dim[0].label.split(',') if message.layout.dim else []


def decode(message):
    """Return the values of a status message by field name, ``{name: value}``."""
    return dict(zip(field_names(message), message.data, strict=False))
