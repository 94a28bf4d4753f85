"""What both lockstep drivers ask of the ROS graph: whether the readers they wait for matched.

In lockstep no message may be lost, so each node starts its loop only once the readers the
graph knows of have matched its writers (a recorder started first gets every message from
t = 0), and checks that on a steady-clock timer of period ``LOCKSTEP_POLL``.  Both nodes run
on simulated time without taking ``/clock`` back from the graph: each sets its clock to the
ticks it handles (:func:`clock_off_topic`).
"""

from rclpy.clock import ClockType
from rclpy.time import Time
from rosgraph_msgs.msg import Clock as ClockMessage

from hydro_backstepping.nodes import topics

LOCKSTEP_POLL = 0.01  # [s] steady-clock period of both nodes' lockstep checks
MATCH_LIMIT = 5.0  # [s] longest wait for the graph's readers to match (a wrong QoS never does)


def readers_matched(node, publisher, at_least=0):
    """Whether ``publisher`` matched every reader the graph knows of on its topic.

    And ``at_least`` readers in any case.  A participant that joined a moment ago may not show
    all its readers yet: callers that start a loop wait a little longer.
    """
    return publisher.get_subscription_count() >= max(
        at_least, node.count_subscribers(publisher.topic_name))


def clock_off_topic(node):
    """Return the node's ROS clock, to be set by the caller to each tick it handles.

    rclpy subscribes a node whose ``use_sim_time`` is true to ``/clock`` (resolved: remapped
    where the node's ``/clock`` is).  In lockstep the plant publishes that time with the
    samples stamped with it, so each node knows every tick without it, and taking it from the
    graph costs each node a delivery and a callback per tick.  That subscription is destroyed
    here; the node's clock stays on ROS time.
    """
    clock_topic = node.resolve_topic_name(topics.CLOCK.name)
    for subscription in tuple(node.subscriptions):
        if subscription.topic_name == clock_topic and subscription.msg_type is ClockMessage:
            node.destroy_subscription(subscription)
    return node.get_clock()


def ros_time(stamp_ns):
    """Return the ROS time of tick ``stamp_ns`` [ns], for ``Clock.set_ros_time_override``."""
    return Time(nanoseconds=stamp_ns, clock_type=ClockType.ROS_TIME)
