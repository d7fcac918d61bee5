"""The simulated cell: the MJCF plant, its sensors, actuator faults and disturbances, fault expressions,
and the validation of the plant against the analytical model."""
