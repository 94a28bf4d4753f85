"""Drive a managed node through its states from another process, as ``ros2 lifecycle set`` does.

    client = LifecycleClient('/hydraulic_plant')
    client.change('configure'); client.change('activate'); client.state()

The client calls the node's ``change_state`` and ``get_state`` services
(``lifecycle_msgs/srv/ChangeState``, ``GetState``) from a node and executor of its own, which it
spins while it waits.  A server that has not matched a new client's response reader yet drops
its answer (on a loaded machine, to the first request after discovery); a transition is no
idempotent request, so an unanswered one is not simply sent again: the client asks the state
first, and sends the transition again only if the node has not reached the transition's goal.
"""

import itertools
import time

from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

# The state each transition (by its label) ends in when it succeeds.
GOALS = {'configure': 'inactive', 'activate': 'active', 'deactivate': 'inactive',
         'cleanup': 'unconfigured', 'shutdown': 'finalized'}
SERVICE_TIMEOUT = 30.0  # [s] for the services to appear and for a transition to complete
ATTEMPTS = 5  # requests within a timeout
CHECK_PERIOD = 0.1  # [s] between two calls of a client's check while it waits


class LifecycleError(RuntimeError):
    """A transition that failed or went unanswered, or a node whose state cannot be read."""


class LifecycleClient:
    """Calls ``<node>/change_state`` and ``<node>/get_state`` of the managed node ``target``.

    Parameters
    ----------
    target : str
        The node's fully qualified name, e.g. ``/hydraulic_plant``.
    context : rclpy.context.Context, optional
        The context to make the client's node in (default: the global one).
    check : callable, optional
        Called every ``CHECK_PERIOD`` while the client waits; an exception it raises ends the
        wait (a trial checks that the node's process still runs).
    """

    _names = itertools.count()

    def __init__(self, target, context=None, check=None):
        self.target = target
        self._check = check or (lambda: None)
        self._node = Node(f'lifecycle_client_{next(self._names)}', context=context,
                          start_parameter_services=False)
        self._executor = SingleThreadedExecutor(context=context)
        self._executor.add_node(self._node)
        self._change = self._node.create_client(ChangeState, f'{target}/change_state')
        self._get = self._node.create_client(GetState, f'{target}/get_state')

    def close(self):
        """Destroy the client's node and executor."""
        self._executor.shutdown(timeout_sec=1.0)
        self._node.destroy_node()

    def _answer(self, client, request, timeout):
        """Send ``request`` once; return the response, None when none came in ``timeout`` s."""
        future = client.call_async(request)
        deadline = time.monotonic() + timeout
        while not future.done() and time.monotonic() < deadline:
            self._check()
            self._executor.spin_until_future_complete(future, timeout_sec=CHECK_PERIOD)
        if not future.done():
            client.remove_pending_request(future)
            return None
        return future.result()

    def _ready(self, client, timeout):
        deadline = time.monotonic() + timeout
        while not client.wait_for_service(timeout_sec=CHECK_PERIOD):
            self._check()
            if time.monotonic() > deadline:
                raise LifecycleError(f'{client.srv_name} did not appear within {timeout:g} s: '
                                     f'is {self.target} running, and a managed node?')

    def state(self, timeout=SERVICE_TIMEOUT):
        """Return the node's state label (``unconfigured``, ``inactive``, ``active``, ...)."""
        self._ready(self._get, timeout)
        for _ in range(ATTEMPTS):
            response = self._answer(self._get, GetState.Request(), timeout / ATTEMPTS)
            if response is not None:
                return response.current_state.label
        raise LifecycleError(f'{self.target} did not answer get_state within {timeout:g} s')

    def change(self, transition, timeout=SERVICE_TIMEOUT):
        """Trigger ``transition`` (a label of GOALS); return whether it succeeded.

        Raises LifecycleError when the node does not answer within ``timeout`` s.
        """
        goal = GOALS[transition]
        self._ready(self._change, timeout)
        request = ChangeState.Request(transition=Transition(label=transition))
        for _ in range(ATTEMPTS):
            response = self._answer(self._change, request, timeout / ATTEMPTS)
            if response is not None:
                return response.success
            if self.state(timeout) == goal:
                return True
        raise LifecycleError(f'{self.target} did not answer the {transition} transition '
                             f'within {timeout:g} s')

    def drive(self, *transitions, timeout=SERVICE_TIMEOUT):
        """Trigger ``transitions`` in order; LifecycleError naming the first that fails."""
        for transition in transitions:
            if not self.change(transition, timeout):
                raise LifecycleError(
                    f'{self.target}: the {transition} transition failed (the node is '
                    f'{self.state(timeout)}); its log says why')
