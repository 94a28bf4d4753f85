"""The package's QoS profiles, each with the reason for it: both nodes, the tools and the tests.

Wall mode (``time_mode: wall``) runs on steady-clock timers, where the newest sample matters;
lockstep, where the plant waits for every command and no sample may be lost.
"""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

# Wall mode, the sensor topics, the command, the status and diagnostics: reliable, keep-last 10.
# A history of 10 holds what arrives at 1 kHz until the executor takes it, where shallower ones
# lose samples (docs/nodes.md, "Topics: history and bytes"): what a reader that must have every
# sample needs (a listener of the tests); the controller wants the newest one (below).  A
# reliable writer also serves best-effort readers (the plant's command subscription), lets
# every subscriber and recorder match and the bag recorder lose nothing.  Keep-last 10 also
# bounds how old a sample the middleware still repairs for a reader that fell behind: a deep
# history delivers repairs long after they matter (the controller must get the newest sample,
# not an old one).
QOS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                 reliability=ReliabilityPolicy.RELIABLE)

# Wall mode, the controller's sensor readers: reliable, keep-last 1.  The controller steps on
# the newest complete tick; a deeper history queued the samples of a controller that fell behind,
# and it worked through them in order, as many periods behind as the history was deep.  A sample
# overwritten before it was taken has a newer one behind it; its tick then goes without a step,
# which the next tick makes up for: more missed periods, far less tracking error (both measured
# in docs/benchmarks/history.md, "How it got there").
SENSOR_READER_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                               reliability=ReliabilityPolicy.RELIABLE)

# Wall mode, the plant's command subscription: best effort matches reliable and best-effort
# publishers alike; the next command replaces a lost one a period later, and the watchdog
# covers a silence.
COMMAND_QOS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.BEST_EFFORT)

# Lockstep writers (samples, commands, status): the plant waits for every command, so no
# sample is ever dropped for a newer one and no reader needs the newest first.  They keep 5 s
# of simulated time at 1 kHz, durable: a reader that fell behind (a recorder starved of CPU)
# gets every sample repaired, and a durable reader that matched late (a recorder on a loaded
# machine) gets them from t = 0.
LOCKSTEP_QOS = QoSProfile(depth=5000, history=HistoryPolicy.KEEP_LAST,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)

# Lockstep readers (the controller's samples, the plant's stamped commands): reliable,
# volatile, they take what comes from when they match.
LOCKSTEP_READER_QOS = QoSProfile(depth=100, history=HistoryPolicy.KEEP_LAST,
                                 reliability=ReliabilityPolicy.RELIABLE)

# A reader that takes the newest message only when it asks (the trial's monitor of the
# controller's status): keep-last 1, best effort, so nothing waits for a repair.
NEWEST_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                        reliability=ReliabilityPolicy.BEST_EFFORT)

# /clock: only the newest time matters.
CLOCK_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                       reliability=ReliabilityPolicy.RELIABLE)

# controller/settings, latched: the start-up settings and up to 99 changes for a subscriber
# that joins late.
SETTINGS_QOS = QoSProfile(depth=100, history=HistoryPolicy.KEEP_LAST,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
