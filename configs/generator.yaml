# gpibot sim generator: section 3 of the paper. Every value shown is the default; delete
# what you do not change. Units: s, rad, rad/s.
plant:
  b1: 1.0               # damping (1/s), unknown to the controller
  b2: 21.3360           # known to the controller (times kappa_b2 in the sweep)
  b3: 20.0              # known to the controller (times kappa_b3 in the sweep)
  x1_eq: 1.0            # initial equilibrium load angle (rad)
  x3_eq: 0.8912         # equilibrium admittance; Pm = b2 sin(x1_eq) x3_eq
  zeta_amplitude: 0.005 # external perturbation 0.005 exp(sin^2(3t) cos(3t)) cos(0.3t)
  fault_start_s: 2.0    # three-phase short circuit (Pm = 0) in the fault run
  fault_duration_s: 0.2
observer:               # p_o(s) = (s^2 + 2 zeta wn s + wn^2)^3
  zeta: 1.0
  wn: 20.0
  hold: foh             # measurement between samples: foh (linear) or zoh (held)
controller:             # p_c(s) = (s^2 + 2 zeta wn s + wn^2)(s + pole)
  zeta: 1.0
  wn: 3.0
  pole: 3.0
clutch:                 # s_f(t) = sin^q(pi t / (2 eps)) until eps
  eps: 3.0
  q: 8
manoeuvre:              # rest-to-rest Bezier from start to end between t1 and t2
  t1: 5.0
  t2: 10.0
  start: 1.0
  end: 0.6
dt: 0.001               # sample period (s)
duration: 15.0          # s
substeps: 2             # RK4 steps of the plant per sample
