"""Physical constants and thresholds the optimiser and the evaluator share, each defined once.

The settings classes take their defaults from here (`config.ContactConfig.object_mass`,
`evaluate.EvalConfig.object_mass_kg`, ...), so the task wrenches the optimiser balances, the
pull the rollouts apply and the contact threshold of the metrics and the score agree.
"""

GRAVITY = 9.81
"""Standard gravity, m/s^2."""

OBJECT_MASS_KG = 0.1
"""Mass of the grasped object, kg: the weight the task wrenches balance and the mass of the
simulated free body (DexGraspBench's protocol)."""

CONTACT_THRESHOLD_M = 0.003
"""A hand sample (or geom) within this distance of the object's surface is in contact, m: the
metrics' contact area, the fingertip count of the score features, the report's contacts."""
