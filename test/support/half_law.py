"""A law of a few lines for the tests: the weighted backstepping law's force, halved.

``HALF`` is its record, registered in process by the tests or through an entry point as
another package would; ``NOT_A_LAW`` and ``TAKEN`` are what a broken entry point names.
"""

from hydro_backstepping.core.laws import Law


def half_backstepping(inputs, estimates, state, reference, time):
    """Evaluate the weighted backstepping law and halve its force."""
    errors = inputs.compiled(state, reference)
    return errors._replace(force=0.5 * errors.force), None


HALF = Law('half_backstepping', half_backstepping)
NOT_A_LAW = 'half_backstepping'
TAKEN = Law('pid', half_backstepping)
