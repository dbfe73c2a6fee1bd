"""The symbolic model: transmissions, kinematics, the Lagrangian dynamics in motor coordinates and
its independent direct route, the numeric reference, the simplified models, and their CasADi
functions (the form every later stage consumes)."""
