# Fig. 3 of the FEM-LD paper: a hinged-hinged filament with EI/(kT L) = 100 meshed with 10
# Hermite elements, the paper's Euler-Maruyama step and element-uniform noise (Eq. 8).
# Reduced units: kT = xi = L = 1, so tau_1 = xi L^4 / (pi^4 EI) = 1.03e-4.
model:
  dimension: 2
  element: beam2d
  bath: {kT: 1.0, xi: 1.0, xi_axial: 0.0, noise: element}
  filaments:
    - id: f1
      points: [[0.0, 0.0], [1.0, 0.0]]
      n_elements: 10
      material: {EI: 100.0}
  supports:
    - {type: hinge, filament: f1, at: start}
    - {type: hinge, filament: f1, at: end}
integrator: {type: euler-maruyama, dt: 4.0e-10}   # 0.50 of the explicit stability limit
run: {t_end: 5.0e-4, burn_in: 1.0e-4, sample_every: 50, ensemble: 256, seed: 1}
observe: [midpoint_w2, midpoint_deflection, energy]
