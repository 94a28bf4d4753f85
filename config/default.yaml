# Default trial: the valve, cylinder and load of the paper, tracked on a sine about mid stroke.
# The model section (/**) is read by both nodes so the plant and the controller share one model.
/**:
  ros__parameters:
    spool_mass: 0.05  # [kg] ms
    spool_stiffness: 2.0e+4  # [N/m] ks
    spool_damping: 20.0  # [N*s/m] bs
    spool_travel_limit: 0.001  # [m] z_max
    solenoid_force_limit: 60.0  # [N] F_max
    solenoid_force_constant: 25.0  # [N/A] K_i
    piston_flow_gain: 2.138e-4  # [m^2/(s*Pa^0.5)] kP
    rod_flow_gain: 2.138e-4  # [m^2/(s*Pa^0.5)] kR
    flow_smoothing: 1.0e+4  # [1/m] gamma of (19)-(20); the paper uses 1000, see README
    piston_area: 1.140e-3  # [m^2] AP
    rod_side_area: 9.42e-4  # [m^2] AR
    cylinder_length: 0.3  # [m] L in V_P = AP x and V_R = AR (L - x)
    dead_length: 0.025  # [m] Remark 3
    load_mass: 20.0  # [kg] mL
    load_damping: 500.0  # [N*s/m] bL
    load_stiffness: 0.0  # [N/m] kL
    load_force: 200.0  # [N] FL
    bulk_modulus: 1.0e+9  # [Pa] beta_e
    internal_leakage: 1.0e-13  # [m^3/(s*Pa)] Cip
    external_leakage: 1.0e-14  # [m^3/(s*Pa)] Cep
    supply_pressure: 7.171e+6  # [Pa] PS
    tank_pressure: 0.0  # [Pa] PT
