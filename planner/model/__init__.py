"""The robot: kinematic and dynamic model, its symbolic CasADi form, the task space."""
