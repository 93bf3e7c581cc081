# Layered tissue: skin, fat, muscle. Every value here is an ASSUMPTION (no source
# values are reproduced in the thesis, which only says each layer needs its own
# penetration force, Ch 2.5); they are scaled from the liver profile to show the
# multiple-puncture behaviour of Fig 2.2 "with skin access", not fitted to data.
name: skin_fat_muscle
description: "Skin over fat over muscle (assumed values; demonstrates per-layer punctures)"
surface_x_m: 0.205
source: "surface position: assumption, 5 mm ahead of the prototype's tip at zero insertion"
layers:
  - name: skin
    start_depth_m: 0.0
    end_depth_m: 0.002
    source: "Assumption: a stiffer membrane than the liver capsule (puncture 2.0 N at ~8 mm)."
    stiffness: {a1_n_per_m: 150.0, a2_n_per_m2: 12500.0}
    puncture_force_n: 2.0
    cutting_force_n: 1.2
    friction: {c_n_n_per_m: -12.0, c_p_n_per_m: 12.0, b_n_ns_per_m2: 500.0, b_p_ns_per_m2: 500.0,
               d_n_n_per_m: -14.0, d_p_n_per_m: 14.0, dv_half_mps: 0.0005}
    lateral: {e1_n_per_m2: 8000.0, e2_n_per_m2: 8000.0, eta_ns_per_m2: 8000.0}
  - name: fat
    start_depth_m: 0.002
    end_depth_m: 0.012
    source: "Assumption: softer than liver, no membrane."
    stiffness: {a1_n_per_m: 0.0, a2_n_per_m2: 0.0}
    puncture_force_n: 0.0
    cutting_force_n: 0.4
    friction: {c_n_n_per_m: -5.0, c_p_n_per_m: 5.0, b_n_ns_per_m2: 300.0, b_p_ns_per_m2: 300.0,
               d_n_n_per_m: -6.0, d_p_n_per_m: 6.0, dv_half_mps: 0.0005}
    lateral: {e1_n_per_m2: 1000.0, e2_n_per_m2: 1000.0, eta_ns_per_m2: 1000.0}
  - name: muscle
    start_depth_m: 0.012
    end_depth_m: 0.15
    source: "Assumption: a fascia (puncture 1.0 N at ~5 mm) over stiffer tissue."
    stiffness: {a1_n_per_m: 100.0, a2_n_per_m2: 20000.0}
    puncture_force_n: 1.0
    cutting_force_n: 1.0
    friction: {c_n_n_per_m: -10.0, c_p_n_per_m: 10.0, b_n_ns_per_m2: 500.0, b_p_ns_per_m2: 500.0,
               d_n_n_per_m: -12.0, d_p_n_per_m: 12.0, dv_half_mps: 0.0005}
    lateral: {e1_n_per_m2: 6000.0, e2_n_per_m2: 6000.0, eta_ns_per_m2: 4000.0}
