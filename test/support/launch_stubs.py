"""The launch file loaded against stand-ins of ``launch`` and ``launch_ros`` (not installed here).

Every action and event class is a :class:`Stub` that keeps its arguments, so a test builds
the launch description, runs its ``OpaqueFunction`` with a context of launch arguments and
calls the event handlers' callbacks as ``ros2 launch`` would, judging the actions they return.
``LaunchConfiguration.perform`` reads the context's arguments; ``matches_action`` matches one
action, as launch's own does.
"""

from contextlib import contextmanager
import importlib.util
import sys
import types

from support.paths import REPO

LAUNCH_FILE = REPO / 'launch' / 'trial.launch.py'
STUBBED = ('launch', 'launch.actions', 'launch.event_handlers', 'launch.events',
           'launch.events.process', 'launch.substitutions', 'launch_ros', 'launch_ros.actions',
           'ament_index_python', 'ament_index_python.packages')
SHARE = '/opt/share/hydro_backstepping'


class Stub:
    """An action, event or handler: its class name, positional and keyword arguments."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs
        self.name = kwargs.get('name')

    def __getattr__(self, name):
        try:
            return self.__dict__['kwargs'][name]
        except KeyError:
            raise AttributeError(name) from None

    def __repr__(self):
        return f'{type(self).__name__}({self.args}, {self.kwargs})'


class LaunchConfiguration(Stub):
    """A launch argument's value, read from the context's ``launch_configurations``."""

    def perform(self, context):
        return context.launch_configurations[self.args[0]]


class Context:
    """What an OpaqueFunction gets: the launch arguments."""

    def __init__(self, **arguments):
        self.launch_configurations = arguments


def _module(name):
    module = types.ModuleType(name)

    def stub_class(attribute):
        if attribute.startswith('__'):
            raise AttributeError(attribute)
        made = type(attribute, (Stub,), {})
        setattr(module, attribute, made)
        return made
    module.__getattr__ = stub_class
    return module


@contextmanager
def stubbed_launch():
    """Load the launch file against the stand-ins; yield its module."""
    saved = {name: sys.modules.get(name) for name in STUBBED}
    try:
        for name in STUBBED:
            sys.modules[name] = _module(name)
        sys.modules['launch.substitutions'].LaunchConfiguration = LaunchConfiguration
        sys.modules['launch.events'].matches_action = lambda action: (
            lambda candidate: candidate is action)
        sys.modules['ament_index_python.packages'].get_package_share_directory = (
            lambda package: SHARE)
        spec = importlib.util.spec_from_file_location('trial_launch', LAUNCH_FILE)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        yield module
    finally:
        for name, module in saved.items():
            if module is None:
                sys.modules.pop(name, None)
            else:
                sys.modules[name] = module


def arguments(module, **given):
    """Return the launch arguments' values: their defaults, ``given`` overriding."""
    declared = [action for action in module.generate_launch_description().args[0]
                if type(action).__name__ == 'DeclareLaunchArgument']
    values = {action.args[0]: action.kwargs['default_value'] for action in declared}
    values.update(given)
    return values


def trial_actions(module, **given):
    """Run the launch file's OpaqueFunction with the arguments; return its actions."""
    (function,) = [action for action in module.generate_launch_description().args[0]
                   if type(action).__name__ == 'OpaqueFunction']
    return function.kwargs['function'](Context(**arguments(module, **given)))
