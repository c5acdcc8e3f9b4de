"""The engines an episode can run on, and the scalar types of the exact and c engines.

Every command, the reproduction plan and the firmware spec read these tuples, so an engine
or scalar type is named in one place.
"""

# numpy: research, float64; exact: the firmware's Python model; c: the firmware compiled.
ENGINES = ("numpy", "exact", "c")
SCALARS = ("float", "double")  # the firmware's scalar type (exact and c engines)

# Slot markers of the identity table (per landmark identity: the filter slot, or one of these).
# The numpy episode, the exact model and the generated C all use these two values.
LANDMARK_UNSEEN = -2
LANDMARK_REJECTED = -1
