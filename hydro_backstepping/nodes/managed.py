"""Managed (lifecycle) nodes: the ROS 2 states both nodes go through, and ``autostart``.

    ros2 lifecycle set /hydraulic_plant configure
    ros2 lifecycle set /hydraulic_plant activate
    ros2 lifecycle get /hydraulic_plant

:class:`ManagedNode` is an ``rclpy.lifecycle.LifecycleNode`` whose subclass gives four methods:

- ``configure()``: declare and check the parameters, build the plant or the law, make the
  publishers, subscriptions and timers (timers cancelled); InvalidParameterError fails the
  transition, the node stays unconfigured and logs the parameter and what it allows;
- ``activate()`` / ``deactivate()``: start and stop the loop;
- ``cleanup()``: drop what ``configure`` built.

The publishers, subscriptions and timers made while configuring are destroyed by cleanup and
by shutdown (from any state) here, as are those of a configure that failed.  A timer or
subscription callback runs only while what configure built stands: one the executor had queued
before a cleanup or shutdown destroyed its entities (the events executor dispatches such events
later) does nothing, instead of publishing on a destroyed publisher.  Parameters stay
declared: a configure after a cleanup reads their current values.  Shutdown from ``active``
deactivates first.  With ``autostart`` (default true) the node configures and activates itself
when it is made, so ``ros2 run`` gives a running node; a configure that fails then raises the
InvalidParameterError, which ends the process with one line and exit code 2 as before.
"""

import traceback

from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.timer import Timer

from hydro_backstepping.nodes.ros_parameters import (
    InvalidParameterError,
    ParameterSpec,
    declare,
)

AUTOSTART = ParameterSpec(
    'autostart', True, '', None,
    'Configure and activate the node when it starts; false: it waits unconfigured until a '
    'lifecycle manager or ros2 lifecycle set configures it.', True)
ACTIVE = 'active'
INACTIVE = 'inactive'


class ManagedNode(LifecycleNode):
    """A lifecycle node that calls ``configure``, ``activate``, ``deactivate``, ``cleanup``.

    A subclass calls :meth:`start` at the end of its constructor when ``autostart`` is set.

    Raises
    ------
    InvalidParameterError
        From the constructor when ``autostart`` is not a bool.
    """

    def __init__(self, node_name):
        super().__init__(node_name)
        self.autostart = declare(self, (AUTOSTART,))[AUTOSTART.name]
        self.active = False
        self._before = None  # the entities that existed before the latest configure
        self._built = False  # what configure built stands: callbacks run
        self._configure_error = None

    def start(self):
        """Configure and activate (autostart); InvalidParameterError when configure fails."""
        if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
            raise self._configure_error or RuntimeError(
                f'{self.get_name()}: configure failed; the log says why')
        if self.trigger_activate() != TransitionCallbackReturn.SUCCESS:
            raise RuntimeError(f'{self.get_name()}: activate failed; the log says why')

    # What a subclass implements ---------------------------------------------------------------

    def configure(self):
        """Declare and check the parameters, build the rig, make its entities."""
        raise NotImplementedError

    def activate(self):
        """Start the loop."""
        raise NotImplementedError

    def deactivate(self):
        """Stop the loop."""
        raise NotImplementedError

    def cleanup(self):
        """Drop what ``configure`` built (its entities are destroyed here)."""
        raise NotImplementedError

    # Entities whose callbacks run only while configured --------------------------------------

    def create_timer(self, timer_period_sec, callback, *args, **kwargs):
        """``LifecycleNode.create_timer``, its callback run only while configured."""
        return super().create_timer(timer_period_sec, self._while_built(callback), *args,
                                    **kwargs)

    def create_subscription(self, msg_type, topic, callback, *args, **kwargs):
        """``LifecycleNode.create_subscription``, its callback run only while configured."""
        return super().create_subscription(msg_type, topic, self._while_built(callback), *args,
                                           **kwargs)

    def _while_built(self, callback):
        """Return ``callback`` made to do nothing once what configure built is destroyed."""
        def while_built(*arguments):
            if self._built:
                callback(*arguments)
        return while_built

    # Transitions -------------------------------------------------------------------------------

    def on_configure(self, state):
        """Configure; an InvalidParameterError fails the transition (unconfigured)."""
        self._before = self._entities()
        self._configure_error = None
        self._built = True
        try:
            self.configure()
        except InvalidParameterError as error:
            self._destroy_made()
            self._configure_error = error
            if not self.autostart:
                self.get_logger().error(
                    f'configure failed: invalid parameter: {error}; the node stays '
                    f'unconfigured: correct the value in the parameter file (read-only '
                    f'parameters are read at start) and start the node again')
            return TransitionCallbackReturn.FAILURE
        except Exception:
            # rclpy turns an exception of a transition into ERROR without a word.
            self.get_logger().error(f'configure failed:\n{traceback.format_exc()}')
            self._destroy_made()
            return TransitionCallbackReturn.ERROR
        self.get_logger().info('configured')
        return super().on_configure(state)

    def on_activate(self, state):
        """Enable the lifecycle publishers, then start the loop."""
        result = super().on_activate(state)  # enables the lifecycle publishers
        self.activate()
        self.active = True
        self.get_logger().info('active')
        return result

    def on_deactivate(self, state):
        """Stop the loop, then disable the lifecycle publishers."""
        self._stop()
        self.get_logger().info('inactive')
        return super().on_deactivate(state)

    def on_cleanup(self, state):
        """Drop what configure built and destroy its entities."""
        self._drop()
        self.get_logger().info('unconfigured')
        return super().on_cleanup(state)

    def on_shutdown(self, state):
        """From any state: deactivate if active, clean up if configured."""
        if state.label == ACTIVE:
            self._stop()
        if state.label in (ACTIVE, INACTIVE):
            self._drop()
        self.get_logger().info('finalized')
        return super().on_shutdown(state)

    def _stop(self):
        self.deactivate()
        self.active = False

    def _drop(self):
        self.cleanup()
        self._destroy_made()

    def _entities(self):
        return {*self.publishers, *self.subscriptions, *self.timers}

    def _destroy_made(self):
        """Destroy the publishers, subscriptions and timers made since the latest configure."""
        self._built = False
        for entity in self._entities() - self._before:
            if isinstance(entity, Timer):
                self.destroy_timer(entity)
            elif entity in set(self.subscriptions):
                self.destroy_subscription(entity)
            else:
                self.destroy_lifecycle_publisher(entity)  # a plain publisher too
        self._before = None
