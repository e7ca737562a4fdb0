"""The scenario's limits: the largest and smallest values a scenario may hold (no other concern here).

The scenario's schema validates against them; the command line, the study files and the nodes' parameters
(:data:`vbi_common.node_parameters.NODE_PARAMETERS`) take the same limits from here.
"""

#: Largest road or noise seed anywhere (scenario, command line, ROS parameter).
MAX_SEED = 2**32 - 1
#: Range of a vehicle's speed anywhere (scenario traffic, command line, ROS parameter).
MIN_SPEED_M_S, MAX_SPEED_M_S = 0.01, 500.0
#: Largest noise density (units/sqrt(Hz)) and bias (units) of a virtual sensor, so that every noisy sample is finite.
MAX_NOISE = 1.0e3
MAX_DAMAGE_REGIONS = 50
#: Largest Rayleigh–Ritz basis (eq 12): longitudinal and transverse terms.
MAX_LONGITUDINAL_TERMS = 60
MAX_TRANSVERSE_TERMS = 30
MAX_TRAFFIC_VEHICLES = 32
#: Latest entry time of a vehicle of the traffic [s].
MAX_ENTRY_TIME_S = 3600.0
#: Most DOFs of a ``linear`` vehicle.
MAX_LINEAR_DOFS = 200
#: Range of a deck temperature and of its reference [degC] (the scenario's temperature, a monitoring profile).
MIN_DECK_TEMPERATURE_C, MAX_DECK_TEMPERATURE_C = -100.0, 100.0
#: Longest interval a monitoring timeline holds the deck temperature (and so E(T)) constant [s].
MAX_TEMPERATURE_INTERVAL_S = 60.0
