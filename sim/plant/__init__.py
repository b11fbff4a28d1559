"""The plant: the MuJoCo vehicle (``models/quad.xml``), its sensors, the wind, the faults.

Everything the flight controller does not know: the physics and what the sensors
measure of it (:mod:`sim.plant.vehicle`, :mod:`sim.plant.sensors`, :mod:`sim.plant.wind`,
:mod:`sim.plant.drag`, :mod:`sim.plant.faults`, :mod:`sim.plant.energy`, the state types
:mod:`sim.plant.state`).
"""
