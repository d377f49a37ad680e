# The Fig. 4 curve as a sweep: 11 end shortenings eps = 0, 1, ..., 10 eps_c0 (2D), 8 replicas of
# 4 members each per point.  The displacement and the seed are zipped, so every point has its
# own random streams (replica r of a point draws from SeedSequence(seed).spawn(8)[r]).
#
#   femld sweep examples/sweep_fig4.yaml --out runs/fig4          # all cores
#   femld sweep examples/sweep_fig4.yaml --out runs/fig4 --resume # after an interruption
#
# results.csv: axial_force_mean / axial_force_sem against model.supports.1.displacement; divide
# by F_c0 = pi^2 EI / L^2 = 986.96 and compare with femld.theory.buckling (see fig4_buckling.py).
scene: sweep_fig4_base.yaml
zip: true
vary:
  model.supports.1.displacement:
    - [0.0, 0.0]
    - [-0.0009869604401, 0.0]
    - [-0.00197392088, 0.0]
    - [-0.00296088132, 0.0]
    - [-0.00394784176, 0.0]
    - [-0.004934802201, 0.0]
    - [-0.005921762641, 0.0]
    - [-0.006908723081, 0.0]
    - [-0.007895683521, 0.0]
    - [-0.008882643961, 0.0]
    - [-0.009869604401, 0.0]
  run.seed: [200, 201, 202, 203, 204, 205, 206, 207, 208, 209, 210]
replicas: 8
