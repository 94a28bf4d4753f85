"""The simulated rig as the plant node's time-mode driver runs it: advance, sample, command.

:class:`PlantRig` holds the true plant, its sensors, the command gate and the sensor
publishers, and offers what every driver of :mod:`~hydro_backstepping.nodes.time_modes` does
with them, whatever decides when: integrate a span under the gate's command, publish the
samples of a tick, hand the gate a command.  The driver decides when each happens.
"""

from hydro_backstepping.core.model import ModelDomainError


class PlantRig:
    """The rig a plant driver advances, samples and commands.

    Parameters
    ----------
    plant : HydraulicPlant
        The true plant.
    sensors : SensorModel
        Its sensors.
    gate : CommandGate
        The watchdog, non-finite rejection and force limit of the commands.
    samples : SensorMessages
        The sensor publishers, one tick at a time.
    monitor : PlantMonitor
        Logs what the gate does and notes how long a tick took.
    logger : rclpy.impl.rcutils_logger.RcutilsLogger
        The node's logger: a model fault is logged once.

    Attributes
    ----------
    force : float
        The force command applied in the latest period [N]; 0 while the rig stands still.
    fault : str or None
        The model fault that stopped the physics (the sensor topics stop with it).
    """

    def __init__(self, plant, sensors, gate, samples, monitor, logger):
        self.plant, self.sensors, self.gate = plant, sensors, gate
        self._samples, self._monitor, self._logger = samples, monitor, logger
        self.force = 0.0
        self.fault = None

    def receive(self, force, now):
        """Hand a command [N] that arrived at ``now`` [s] to the gate; log what it did."""
        self._monitor.received(force, self.gate.receive(force, now))

    def malformed(self, reason):
        """Log a command that did not decode (``reason``): it is ignored."""
        self._monitor.malformed(reason)

    def advance(self, now, duration):
        """Integrate ``duration`` [s] under the gate's command at ``now`` [s].

        Return False, and from then on the sensor topics stop, after a model fault.
        """
        self.force = self.gate.command(now)
        self._monitor.watchdog()
        if self.fault is not None:
            return False
        try:
            self.plant.advance(self.force, duration)
        except ModelDomainError as error:
            self.fault = str(error)
            self._logger.error(f'{self.fault}; sensor topics stop')
            return False
        return True

    def publish(self, stamp_ns):
        """Publish what the sensors read of the current state, stamped ``stamp_ns`` [ns]."""
        self._samples.publish(self.sensors.measure(self.plant.state), stamp_ns,
                              self.sensors.options)

    def publish_again(self):
        """Publish the samples published last again, as they were."""
        self._samples.publish_again()

    def tick_took(self, duration):
        """Note that a tick took ``duration`` [s] of wall time."""
        self._monitor.tick_took(duration)

    def stand_still(self):
        """Set the valve force to 0 N: the node is inactive until it is activated again."""
        self.force = 0.0
