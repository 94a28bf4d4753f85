"""Physical parameters of the valve, cylinder and load (SI units, REP 103).

One set of numbers is shared by the plant (the simulated hardware) and the controller (its
model of that hardware): in the YAML they live in the ``/**:`` section so the two nodes
cannot drift apart by accident.  Every field carries its unit, its allowed range and a short
note on where the default comes from; the nodes build their parameter descriptors from this
table, so the documentation, the descriptors and the validation are one thing.

The defaults describe a Bosch NG6 4WRPEH 6 class servo-solenoid valve (24 L/min at 35 bar
per metering edge) driving a 1.5 in bore, 5/8 in rod cylinder with a 0.25 m stroke.
"""

from dataclasses import dataclass, fields, replace

from hydro_backstepping.core.specs import check_ranges, spec


@dataclass(frozen=True)
class ModelParameters:
    """Valve, cylinder and load of the paper's Section 2 (eqs. 1-27), in SI units.

    Symbols in the paper: ``ms, ks, bs`` (4-6), ``kP, kR, gamma`` (14-20),
    ``AP, AR, L, mL, bL, kL, FL`` (8-13), ``beta_e, Cip, Cep, PS, PT`` (12-15, 27).
    """

    # Spool and solenoid, eqs. (4)-(6).
    spool_mass: float = spec(
        0.05, 'kg', 1e-4, 10.0,
        'ms: moving mass of spool and armature (NG6 spool with solenoid armature).')
    spool_stiffness: float = spec(
        2.0e4, 'N/m', 1.0, 1e8,
        'ks: centring spring rate; with ms it puts the spool mode at 100 Hz.')
    spool_damping: float = spec(
        20.0, 'N*s/m', 0.0, 1e5,
        'bs: viscous spool damping; damping ratio 0.32 with ms and ks.')
    spool_travel_limit: float = spec(
        1.0e-3, 'm', 1e-5, 0.1,
        'z_max: spool travel to the hard stops, +-1 mm for an NG6 spool.')
    solenoid_force_limit: float = spec(
        60.0, 'N', 0.1, 1e4,
        'F_max: largest force the solenoid can produce (either direction).')
    solenoid_force_constant: float = spec(
        25.0, 'N/A', 0.01, 1e4,
        'K_i: force per ampere of a proportional solenoid past its approach zone.')

    # Metering edges, eqs. (14)-(20).
    piston_flow_gain: float = spec(
        2.138e-4, 'm^2/(s*Pa^0.5)', 1e-8, 1.0,
        'kP: Q = kP z sqrt(dp); 24 L/min at dp = 35 bar and z = 1 mm.')
    rod_flow_gain: float = spec(
        2.138e-4, 'm^2/(s*Pa^0.5)', 1e-8, 1.0,
        'kR: as kP, for the rod-side edges (symmetric spool).')
    flow_smoothing: float = spec(
        1.0e4, '1/m', 1.0, 1e7,
        'gamma of eqs. (19)-(20); 1e4 keeps the zero dynamics inside (27), 1000 is the paper.')

    # Cylinder and load, eqs. (8)-(13) and Remark 3.
    piston_area: float = spec(
        1.140e-3, 'm^2', 1e-6, 1.0,
        'AP: 1.5 in bore.')
    rod_side_area: float = spec(
        9.42e-4, 'm^2', 1e-6, 1.0,
        'AR: annulus of a 1.5 in bore with a 5/8 in rod; must be smaller than AP.')
    cylinder_length: float = spec(
        0.30, 'm', 1e-3, 10.0,
        'L in V_P = AP x and V_R = AR (L - x): stroke plus both dead lengths.')
    dead_length: float = spec(
        0.025, 'm', 1e-4, 1.0,
        'Remark 3: oil column left at each end of the stroke; x in [dead, L - dead].')
    load_mass: float = spec(
        20.0, 'kg', 1e-3, 1e5,
        'mL: piston, rod and load.')
    load_damping: float = spec(
        500.0, 'N*s/m', 0.0, 1e7,
        'bL: viscous friction of seals and load guide.')
    load_stiffness: float = spec(
        0.0, 'N/m', 0.0, 1e9,
        'kL: load spring; none by default.')
    load_force: float = spec(
        200.0, 'N', -1e6, 1e6,
        'FL: constant external load, positive against extension.')

    # Fluid and supply, eqs. (12)-(15) and (27).
    bulk_modulus: float = spec(
        1.0e9, 'Pa', 1e6, 1e11,
        'beta_e: effective bulk modulus of mineral oil with some entrained air and hose.')
    internal_leakage: float = spec(
        1.0e-13, 'm^3/(s*Pa)', 0.0, 1e-8,
        'Cip: leakage across the piston seal.')
    external_leakage: float = spec(
        1.0e-14, 'm^3/(s*Pa)', 0.0, 1e-8,
        'Cep: leakage past the rod seal to the outside.')
    supply_pressure: float = spec(
        7.171e6, 'Pa', 1e4, 1e8,
        "PS: 1040 psi, from the square roots of the paper's Fig. 4.")
    tank_pressure: float = spec(
        0.0, 'Pa', -1e5, 1e7,
        'PT: return line, gauge pressure.')

    def __post_init__(self):
        """Reject values outside their ranges and sets that contradict themselves."""
        check_ranges(self)
        if self.supply_pressure <= self.tank_pressure:
            raise ValueError(f'supply_pressure ({self.supply_pressure:g} Pa) must be above '
                             f'tank_pressure ({self.tank_pressure:g} Pa)')
        if self.rod_side_area >= self.piston_area:
            raise ValueError(f'rod_side_area ({self.rod_side_area:g} m^2) must be smaller than '
                             f'piston_area ({self.piston_area:g} m^2) on a single-rod cylinder')
        if 2.0 * self.dead_length >= self.cylinder_length:
            raise ValueError(f'dead_length ({self.dead_length:g} m) must be less than half of '
                             f'cylinder_length ({self.cylinder_length:g} m)')

    @property
    def stroke_limits(self):
        """Lowest and highest piston position x [m] (Remark 3, eq. 16)."""
        return self.dead_length, self.cylinder_length - self.dead_length

    @property
    def holding_force_range(self):
        """Lowest and highest load [N] the cylinder holds at rest with PT <= PP, PR <= PS (8).

        PT AP - PS AR (pulling the rod out) to PS AP - PT AR (pushing it in); a load FL + kL x
        outside it moves the piston to an end stop whatever the valve does.
        """
        return (self.tank_pressure * self.piston_area - self.supply_pressure * self.rod_side_area,
                self.supply_pressure * self.piston_area - self.tank_pressure * self.rod_side_area)

    def unholdable_load(self, piston_position):
        """Return why the load cannot be held at ``piston_position`` [m], or '' if it can."""
        held = self.load_force + self.load_stiffness * piston_position
        low, high = self.holding_force_range
        if low <= held <= high:
            return ''
        return (f'the load FL + kL x = {held:g} N at x = {piston_position:g} m is beyond what '
                f'the cylinder can hold, [{low:g}, {high:g}] N from PT and PS: the piston will '
                f'be pushed to its {"low" if held > high else "high"} end stop and condition '
                f'(27) will fail; lower load_force or raise supply_pressure')

    def with_changes(self, **changes):
        """Return a validated copy with some fields replaced."""
        return replace(self, **changes)

    @classmethod
    def from_mapping(cls, values):
        """Build from a mapping such as ROS parameters; unknown names are errors."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f'unknown model parameter(s) {", ".join(unknown)}; '
                             f'valid names are: {", ".join(sorted(known))}')
        return cls(**values)
