"""The plant's side of lockstep: which tick waits for which command, and what to do without one.

In ``lockstep`` the plant is the clock of the rig.  It publishes the samples of sensor tick k,
stamped with the simulated time t_k = k T, and integrates [t_k, t_k+1] only once the command
that answers t_k has arrived.  Only control ticks wait: with a control period of N sensor
periods, ticks k = 0, N, 2N, ... wait and the ones between advance at once under the held
command, as a zero-order hold does.

A command names the tick it answers by its stamp (``solenoid/force_command_stamped``), so the
handshake survives lost, late and repeated messages:

- an answer to the awaited tick advances the plant; any other answer is ignored (counted);
- while the answer is missing, the samples of the awaited tick are sent again every
  ``resend_after`` of wall time.  A controller that started or matched late answers then, and
  one that missed a sample gets it: the topics are reliable, but the middleware repairs a lost
  sample only at its next heartbeat, which can be seconds away, and every tick waits.  A
  controller that already answered sends its answer again, which the plant takes once;
- once the plant has been answered at least once, no answer for ``timeout`` of wall time means
  the controller is gone: the plant runs free, one sensor period per tick of its steady timer,
  under the command gate's watchdog (which counts simulated time), until a controller answers
  again; then it waits for the answer to its newest tick and the lockstep goes on.

With an end (``end_tick``, a trial of a set duration) the plant stops once it has integrated
up to that tick: it publishes ticks 0 to ``end_tick`` - 1 and no more, so a trial of D seconds
at rate R has exactly D x R sensor ticks on every machine, and two runs of one configuration
are the same run.

A recorder is part of the lock too: it confirms the newest tick it has taken
(``recorded``), and while one is there the plant publishes no tick more than
``recorder_window`` ticks ahead of that.  A recorder that stalls, for however long, stalls the
plant instead of losing samples that its publishers' history (``qos.LOCKSTEP_QOS``) no longer
holds; while it waits for the recorder the plant awaits no answer, so it neither resends nor
runs free.

Before the first answer the plant waits at t = 0 however long it takes: a simulator paused
until its controller is there.  A stall of the whole loop longer than ``timeout`` (a stopped
process that holds a shared-memory port's lock can block its peers' ``publish()``) also makes
the plant run free; it is counted, and the trial's report then shows it differs from its twin.
:class:`Lockstep` is that bookkeeping with the wall time passed in, so it is tested without a
clock or a middleware.
"""

WAIT, RESEND, RUN_FREE = 'wait', 'resend', 'run free'  # what poll() asks for
TAKE, IGNORE, RESUME = 'take', 'ignore', 'resume'  # what answer() makes of a command


class Lockstep:
    """Tick counter and handshake state of a plant in lockstep.

    Parameters
    ----------
    sensor_period_ns : int
        Sensor period T [ns].
    control_every : int
        Sensor periods per control period, >= 1.
    timeout : float
        Wall time [s] without the awaited answer after which the plant runs free.
    resend_after : float
        Wall time [s] after which the samples of an unanswered tick are sent again.
    end_tick : int, optional
        The tick the plant stops at (not published); None runs without end.
    recorder_window : int
        Ticks the plant may publish beyond the newest one a recorder confirmed.

    Attributes
    ----------
    tick : int
        The sensor tick whose samples were published last.
    awaiting : bool
        Whether that tick waits for its command.
    free_running : bool
        Whether the plant advances on its own timer (no controller answered in time).
    answers, ignored_answers, timeouts, resends : int
        Answers taken, answers ignored (another tick's, or repeated), times the plant began to
        run free, resends of a tick's samples.
    """

    def __init__(self, sensor_period_ns, control_every, timeout, resend_after, end_tick=None,
                 recorder_window=500):
        if control_every < 1:
            raise ValueError(f'control_every must be >= 1, got {control_every!r}')
        if end_tick is not None and end_tick < 1:
            raise ValueError(f'end_tick must be >= 1, got {end_tick!r}')
        if recorder_window < 1:
            raise ValueError(f'recorder_window must be >= 1, got {recorder_window!r}')
        self.end_tick = end_tick
        self.recorder_window = recorder_window
        self.confirmed = -1  # the newest tick a recorder confirmed
        self.sensor_period_ns = sensor_period_ns
        self.control_every = control_every
        self.timeout = timeout
        self.resend_after = resend_after
        self.tick = 0
        self.awaiting = False
        self.free_running = False
        self.answers = 0
        self.ignored_answers = 0
        self.timeouts = 0
        self.resends = 0
        self._published_at = None  # wall time [s] the awaited tick was first published
        self._sent_at = None  # wall time [s] its samples were last sent

    def recorded(self, stamp_ns):
        """Record that a recorder has taken every sample up to the tick stamped ``stamp_ns``."""
        self.confirmed = max(self.confirmed, stamp_ns // self.sensor_period_ns)

    def recorder_behind(self):
        """Whether the next tick would be more than the window ahead of the recorder."""
        return self.tick + 1 - self.confirmed > self.recorder_window

    @property
    def finished(self):
        """Whether the plant has reached its end tick: it publishes and advances no more."""
        return self.end_tick is not None and self.tick >= self.end_tick

    @property
    def time_ns(self):
        """Simulated time of the current tick [ns]."""
        return self.tick * self.sensor_period_ns

    def is_control_tick(self, tick=None):
        """Whether sensor tick ``tick`` (default: the current one) waits for a command."""
        return (self.tick if tick is None else tick) % self.control_every == 0

    def published(self, wall):
        """Record that the samples of the current tick went out at wall time ``wall`` [s]."""
        self._sent_at = wall
        if not self.awaiting:
            self._published_at = wall
        self.awaiting = not self.free_running and self.is_control_tick()

    def resumed(self, wall):
        """Restart the wait for the awaited tick's command at wall time ``wall`` [s].

        After a pause of the plant, its timeout counts from when it runs again.
        """
        self._published_at = self._sent_at = wall

    def advanced(self):
        """Record that the plant integrated one sensor period: the next tick is current."""
        self.tick += 1
        self.awaiting = False

    def answer(self, stamp_ns):
        """Judge a command stamped ``stamp_ns`` [ns]: TAKE, IGNORE or RESUME.

        TAKE: it answers the awaited tick; apply it and advance.  IGNORE: it answers another
        tick, or the awaited one again.  RESUME: a controller answered during a free run; the
        plant advances to its next control tick (if the current one is not) and waits there.
        """
        if self.free_running:
            self.free_running = False
            self.ignored_answers += 1
            return RESUME
        if self.awaiting and stamp_ns == self.time_ns:
            self.awaiting = False
            self.answers += 1
            return TAKE
        self.ignored_answers += 1
        return IGNORE

    def poll(self, wall):
        """Say what the plant should do at wall time ``wall`` [s]: WAIT, RESEND or RUN_FREE."""
        if self.finished:
            return WAIT
        if self.free_running:
            return RUN_FREE
        if not self.awaiting:
            return WAIT
        if self.answers and wall - self._published_at > self.timeout:
            self.free_running = True
            self.awaiting = False
            self.timeouts += 1
            return RUN_FREE
        if wall - self._sent_at > self.resend_after:
            self.resends += 1
            return RESEND
        return WAIT
