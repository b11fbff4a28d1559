"""The simulated vehicle: MuJoCo model, sensors, state estimation (see each module)."""
