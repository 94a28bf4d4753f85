"""The PlotJuggler and Foxglove layouts in config/ name what a trial's bag holds, by field name.

Every topic and field a layout plots is found in a bag of the trial topics, each series of
``controller/status`` is labelled with the name of the field at its index, and the constants
(PS, PT, the ambient pressure) are the default configuration's.  test_trial.py checks the same
against the bag of a real trial.
"""

import pytest
from test_report import status_rows, write_trial_bag

from support.layouts import SHARED, STATUS, check_foxglove, check_plotjuggler, first_messages


@pytest.fixture(scope='module')
def messages(tmp_path_factory):
    """Return the first message of each topic of a bag of the trial topics."""
    columns = {name: values[:50] for name, values in status_rows().items()}
    return first_messages(write_trial_bag(tmp_path_factory.mktemp('layouts') / 'bag', columns,
                                          ambient_pressure=SHARED['ambient_pressure']))


def test_every_series_of_the_plotjuggler_layout_is_in_a_trial_bag_by_its_fields_name(messages):
    check_plotjuggler(messages)


def test_every_path_of_the_foxglove_layout_is_in_a_trial_bag_with_its_fields_name(messages):
    check_foxglove(messages)


def test_a_field_the_bag_lacks_is_found_missing(messages):
    """The checks can fail: a bag without controller/status lacks the status series."""
    without_status = {topic: message for topic, message in messages.items() if topic != STATUS}
    with pytest.raises(AssertionError, match='not in the bag'):
        check_plotjuggler(without_status)
    with pytest.raises(AssertionError, match='not in the bag'):
        check_foxglove(without_status)
