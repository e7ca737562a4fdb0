# The paper's deck (msg_config/paper_three_span.yaml) with a damaged middle span, for monitoring studies:
# span 2's middle half (x 33-46.2 m) over the full width at 70 % of its bending stiffness, and the 25 x 13 basis
# that damage studies need (docs/validation.md, "Basis and modes": the 9 x 5 paper basis misses the damaged/healthy
# frequency ratios by up to 3.8e-3, 25 x 13 by at most 6.9e-4). Everything else is the paper scenario's.
name: paper_three_span_damaged
description: >
  The paper's three-span plate bridge (l1 = l2 = l3 = 26.4 m) with the middle of span 2 (x 33-46.2 m, full
  width) at 0.7 of its stiffness, crossed by the seven-DOF vehicle of Appendix A, right tyres 1 m from the right
  border (§3.2).

bridge:
  span_lengths_m: [26.4, 26.4, 26.4]
  width_m: 10.7
  thickness_m: 0.95
  youngs_modulus_pa: 14.54e10
  poisson_ratio: 0.3
  mass_per_area_kg_m2: 2375.0
  modal_basis:
    longitudinal_terms: 25    # i in eq 12
    transverse_terms: 13      # j in eq 12
    modes: 13                 # modes superimposed in eq 2
  damping:                    # zeta_1 = zeta_2 = 0.02, others from eq 5 (Table 1)
    kind: rayleigh
    mode_a: 1
    ratio_a: 0.02
    mode_b: 2
    ratio_b: 0.02
  damage:                     # docs/validation.md, "The scenario": regions multiply D (E) by their factor
    - x_m: [33.0, 46.2]       # the middle half of span 2 (26.4-52.8 m)
      y_m: [0.0, 10.7]        # the full width
      stiffness_factor: 0.7

vehicle:                      # Appendix A
  model: seven_dof
  a1_m: 3.153
  a2_m: 1.577
  d_m: 2.05
  s_m: 1.41
  ms_kg: 17000.0
  m1_kg: 600.0
  m2_kg: 1000.0
  jy_kg_m2: 90.0e3
  jx_kg_m2: 13000.0
  jx1_kg_m2: 550.0
  jx2_kg_m2: 600.0
  k1_n_m: 785.0e3
  k2_n_m: 1.57e6
  ks1_n_m: 116.0e3
  ks2_n_m: 373.0e3
  c1_n_s_m: 1.0e2
  c2_n_s_m: 2.0e2
  cs1_n_s_m: 25.0e3
  cs2_n_s_m: 35.0e3

crossing:
  right_tyre_offset_m: 1.0    # right tyres 1 m from the right border (§3.2)
  approach_length_m: 0.0
  free_vibration_tail_s: 1.0

road:
  surface: smooth
  roughness_class: damaged    # eq 16 classes of §2.4
  cutoff_low_cycles_m: 0.015  # Figure 13
  cutoff_high_cycles_m: 10.0
  sample_spacing_m: 0.02
  seed: 0

sensors:
  # points: omitted -> points 1-9 of Figure 6 (mid-span of each span; right border, centreline, far border)
  sample_rate_hz: 200.0

solver:
  time_step_s: 0.001
  tolerance: 1.0e-6
  max_iterations: 50
  window_steps: 0             # 0: the whole crossing in one window (the paper's procedure)
