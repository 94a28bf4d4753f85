"""What both lockstep drivers ask of the ROS graph: whether the readers they wait for matched.

In lockstep no message may be lost, so each node starts its loop only once the readers the
graph knows of have matched its writers (a recorder started first gets every message from
t = 0), and checks that on a steady-clock timer of period ``LOCKSTEP_POLL``.
"""

LOCKSTEP_POLL = 0.01  # [s] steady-clock period of both nodes' lockstep checks
MATCH_LIMIT = 5.0  # [s] longest wait for the graph's readers to match (a wrong QoS never does)


def readers_matched(node, publisher, at_least=0):
    """Whether ``publisher`` matched every reader the graph knows of on its topic.

    And ``at_least`` readers in any case.  A participant that joined a moment ago may not show
    all its readers yet: callers that start a loop wait a little longer.
    """
    return publisher.get_subscription_count() >= max(
        at_least, node.count_subscribers(publisher.topic_name))
