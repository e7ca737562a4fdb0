# An hour of the paper's deck in service (issue 24, docs/monitoring.md): 300 vehicles/h in the right lane (80 %
# the paper's seven-DOF vehicle of Appendix A, 20 % the five-axle truck of msg_config/vehicles/), a calibration truck
# at 2 min, an ambient load ringing the modes, the deck temperature of a day starting at midnight (E falls 0.3 %
# per degree), and from 30 min a stiffness loss of 30 % over span 2's middle half.
# Run: vbi monitor msg_config/monitoring_hour.yaml --out out/hour.zarr
description: an hour of the paper's deck under traffic, ambient vibration, temperature and damage
scenario: paper_three_span.yaml
seed: 0
duration_s: 3600.0
record_s: 600.0
vehicles:
  car: {}                         # the scenario's vehicle (the paper's, Appendix A)
  truck: msg_config/vehicles/five_axle_articulated.yaml
traffic_flow:
  - lane_offset_m: 1.0
    direction: "+x"
    vehicles_per_hour: 300
    mix: {car: 0.8, truck: 0.2}
    speed_m_s: {mean: 22.0, std: 2.0, min: 12.0, max: 32.0}
    min_headway_s: 1.5
scheduled:
  - {time_s: 120.0, variant: truck, lane_offset_m: 1.0, direction: "+x", speed_m_s: 20.0}
ambient:
  pressure_psd_pa2_per_hz: 1.0
  band_hz: [0.5, 50.0]
temperature:
  reference_c: 20.0
  modulus_coefficient_per_c: -0.003
  mean_c: 12.0
  daily_amplitude_c: 8.0
  start_time_of_day_h: 0.0
events:
  - time_s: 1800.0
    damage: [{x_m: [33.0, 46.2], y_m: [0.0, 10.7], stiffness_factor: 0.7}]
