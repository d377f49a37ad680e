# A first run: a hinged extensible filament (EI/(kT L) = 100, EA L/kT = 1e6) with its end
# pushed in by three times the Euler strain, so it buckles and fluctuates (Fig. 4, 2D, n = 4).
# The exact sampler (metropolis) runs at dt = 0.3 xi L^4 / (pi^4 EI) (0.3 of the slowest relaxation
# time of the free filament): its averages are the exact equilibrium of the model at any dt.
# 320 relaxation times after a burn-in of 8 keep R-hat below 1.01 (summary.json: rhat, ess).
# The exact discrete theory (femld.theory.buckling) gives <F> = 1.268 F_c0 = 1251.4, with
# F_c0 = pi^2 EI / L^2 = 987 (axial_force is positive in compression).
model:
  dimension: 2
  element: beam2d
  bath: {kT: 1.0, xi: 1.0, noise: consistent}
  filaments:
    - id: f1
      points: [[0.0, 0.0], [1.0, 0.0]]
      n_elements: 4
      material: {EI: 100.0, EA: 1.0e+6}
  supports:
    - {type: hinge, filament: f1, at: start}
    - {type: prescribed, filament: f1, at: end, displacement: [-0.0029609, 0.0]}
integrator: {type: metropolis, dt: 3.09e-5}
run: {t_end: 3.28e-2, burn_in: 8.2e-4, sample_every: 4, ensemble: 64, seed: 1}
observe: [axial_force, energy, {name: midpoint_w2, filament: f1}]
