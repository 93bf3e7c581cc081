# A liver-like tissue: a thin capsule over parenchyma, along the world x axis.
# Depths are metres past the surface; forces N; per-length values are per metre
# of needle inside the layer. Every value carries its source. The thesis does not
# reproduce Simone & Okamura's fitted stiffness or friction coefficients, so those
# are assumptions, chosen as stated; the only number the thesis quotes is the
# 0.94 N cutting force at 3 mm/s (Okamura et al. 2004, Ch 5.3).
name: liver
description: "Liver-like capsule over parenchyma (Ch 2.5 force model, Ch 4.1.3 SLS lateral)"
# The prototype's tip is at x = 0.20 m at zero insertion: 5 mm of free travel first.
surface_x_m: 0.205
source: "surface position: assumption, 5 mm ahead of the prototype's tip at zero insertion"
layers:
  - name: capsule
    start_depth_m: 0.0
    end_depth_m: 0.0005
    source: >-
      Assumption. Thickness: a thin membrane (0.5 mm). Stiffness and puncture chosen so
      the capsule force a1 z + a2 z^2 (Eq 2.2) reaches the puncture force 1.5 N at
      8 mm of deformation (a1 = 100 N/m gives 0.8 N, a2 the remaining 0.7 N), i.e. a
      puncture force above the 0.94 N cutting force so the drop of Fig 2.3 shows.
      Cutting after puncture: 0.94 N at 3 mm/s (Okamura et al. 2004, thesis Ch 5.3).
    stiffness:
      a1_n_per_m: 100.0
      a2_n_per_m2: 10937.5
    puncture_force_n: 1.5
    cutting_force_n: 0.94
    friction: &liver_friction
      # Per metre of needle in the layer. Assumption: chosen so that 40 mm of shaft
      # slides at 3 mm/s with ~0.45 N, half the cutting force, after the thesis's
      # Ch 2.5 remark that the cutting force is about twice the friction [7].
      c_n_n_per_m: -10.0
      c_p_n_per_m: 10.0
      b_n_ns_per_m2: 500.0
      b_p_ns_per_m2: 500.0
      d_n_n_per_m: -12.0
      d_p_n_per_m: 12.0
      dv_half_mps: 0.0005
    lateral: &liver_lateral
      # Standard linear solid per metre of needle (Eq 4.3). Assumption: E1 = E2 =
      # 3 kPa (N/m^2), the order of soft liver's small-strain modulus used as a
      # Winkler foundation modulus; eta gives a 1 s relaxation time eta/E2. The
      # thesis sets all three to unity (Ch 4.2) "for faster convergence".
      e1_n_per_m2: 3000.0
      e2_n_per_m2: 3000.0
      eta_ns_per_m2: 3000.0
  - name: parenchyma
    start_depth_m: 0.0005
    end_depth_m: 0.15
    source: >-
      Cutting 0.94 N at 3 mm/s (Okamura et al. 2004 as cited in thesis Ch 5.3). No
      membrane: puncture_force_n 0 means the tip cuts on arrival. Friction and SLS
      values: the assumptions stated on the capsule layer.
    stiffness:
      a1_n_per_m: 0.0
      a2_n_per_m2: 0.0
    puncture_force_n: 0.0
    cutting_force_n: 0.94
    friction: *liver_friction
    lateral: *liver_lateral
