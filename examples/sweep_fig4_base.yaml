# Base scene of examples/sweep_fig4.yaml: Fig. 4 of the FEM-LD paper, 2D, short runs.
# A hinged extensible filament, EI/(kT L) = 100 and EA L/kT = 1e6, meshed with 4 elements; the
# end node is moved by `displacement` (the sweep sets it to -eps L).  Reduced units: kT = xi = L = 1,
# tau_1 = xi L^4 / (pi^4 EI) = 1.0266e-4; eps_c0 = pi^2 EI / (EA L^2) = 9.8696e-4.
model:
  dimension: 2
  element: beam2d
  bath: {kT: 1.0, xi: 1.0, xi_axial: 0.0, noise: consistent}
  filaments:
    - id: f1
      points: [[0.0, 0.0], [1.0, 0.0]]
      n_elements: 4
      material: {EI: 100.0, EA: 1.0e6}
  supports:
    - {type: hinge, filament: f1, at: start}
    - {type: prescribed, filament: f1, at: end, displacement: [0.0, 0.0]}
# 0.4 of the explicit stability limit (3.10e-8 at eps = 0, larger under compression)
integrator: {type: euler-maruyama, dt: 1.24e-8}
# 4 tau_1 per run, the first tau_1 discarded; 4 members per replica
run: {t_end: 4.1e-4, burn_in: 1.03e-4, sample_every: 20, ensemble: 4, seed: 200}
observe: [axial_force, midpoint_w2]
