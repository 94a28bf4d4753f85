"""Parameter service calls from the test node to a node in another process."""

import threading

from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.parameter import Parameter

CONTROLLER = '/backstepping_controller'


def call(test_node, service_type, service, request, timeout=15.0, attempts=5):
    """Call a service from the test node and return the response.

    The client is made once per service and test node and kept, so that later calls take
    milliseconds, not a discovery.  A server that has not yet matched the client's response
    reader drops its answer (rmw_fastrtps waits 100 ms for the match, then logs "client will
    not receive response"), which on a loaded machine happens to the first request after
    discovery; so a request left unanswered is sent again, up to ``attempts`` times within
    ``timeout``, and the first answer to any of them is returned.  The parameter services
    called here are idempotent.  (Beside two CPU hogs a 1 kHz sensor feed answered none of
    five requests in 5 s.)
    """
    clients = vars(test_node).setdefault('service_clients', {})
    if service not in clients:
        clients[service] = test_node.node.create_client(service_type, service)
        assert clients[service].wait_for_service(timeout_sec=timeout), f'no {service}'
    answered = threading.Event()
    futures = []
    for _ in range(attempts):
        futures.append(clients[service].call_async(request))
        futures[-1].add_done_callback(lambda _: answered.set())
        if answered.wait(timeout / attempts):
            return next(future.result() for future in futures if future.done())
    raise AssertionError(f'no answer from {service} to {attempts} requests in {timeout} s')


def set_parameters(test_node, changes, node=CONTROLLER):
    """Set parameters of ``node`` in one request; return the SetParametersResult of each."""
    request = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()
                                                for name, value in changes.items()])
    return call(test_node, SetParameters, f'{node}/set_parameters', request).results


def set_parameter(test_node, name, value, node=CONTROLLER):
    """Set one parameter of ``node``; return its SetParametersResult."""
    return set_parameters(test_node, {name: value}, node)[0]


def get_parameter(test_node, name, node=CONTROLLER):
    """Return the value of the parameter ``name`` of ``node``."""
    response = call(test_node, GetParameters, f'{node}/get_parameters',
                    GetParameters.Request(names=[name]))
    return Parameter.from_parameter_msg(ParameterMsg(name=name, value=response.values[0])).value
