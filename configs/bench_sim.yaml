# gpibot run: the simulated bench. Every value shown is the default (the tests check that
# this file loads to exactly the built-in defaults), so `gpibot run` and
# `gpibot run --config configs/bench_sim.yaml` are the same run; delete what you do not change.
# Regenerate with `python tools/bench_config.py`. Units: m, s, rad, rad/s, px; pulse widths in
# PULSOUT units of 2 us (750 = 1.5 ms = stop). The bench: the synthetic camera (sim://) films
# the simulated Boe-Bot (sim.robot), which the fake robot (fakebot://) drives through the
# firmware's byte protocol (docs/protocol.md). See docs/run.md.
controller:                                  # Everything the controller needs besides the reference
  observer:                                  # The velocity observers, one per axis (eq. 34-35)
    injection: integral                      # integral (m = 1, eq. 34) or plain (m = 0, Fig. 8)
    model: input                             # paper: n=1, p=2, v=0; input: n=2, p=1, v = commanded acceleration
    mu1: 1.8
    sigma1: 3.0                              # rad/s
    mu2: 2.3
    sigma2: 4.0                              # rad/s
    plain_pole: 4.0                          # third root of the plain observer (rad/s)
  compensator:                               # The GPI compensator of eq. 33, the same for both axes: closed loop ``(s^2 + 2 zeta1 wn1 s + wn1^2)(s^2 + 2 zeta2 wn2 s + wn2^2)`` (section 4.3)
    zeta1: 1.2
    wn1: 1.8                                 # rad/s
    zeta2: 1.5
    wn2: 1.9                                 # rad/s
  gains: auto                                # auto: the observer and compensator poles scaled by the design rule from the conditions (docs/math/gains.md); paper: section 4.3's poles; fixed: the observer and compensator sections as written
  conditions:                                # The camera and link the loop runs with: what `auto` gains are chosen from
    frame_interval_s: 0.03333333333333333    # time between frames (s)
    latency_s: 0.05                          # age of a pose when the controller gets it (s)
    noise_m: 0.002                           # std of the measured position of a robot at rest (m)
    command_delay_s: 0.0                     # mean time from a command to the robot's first pulse with it (s): the link's trip and the Stamp's pick-up, which the controller predicts over with predict_latency (docs/math/latency.md); 0: none
  gain_rule:                                 # The design rule's requirements (docs/math/gains.md)
    phase_margin_deg: 30.0                   # smallest phase margin with the unpredicted delay (degrees)
    actuator_delay_s: 0.077                  # delay after the command: servo lag (60-70 ms) + half a Stamp tick
    noise_sigmas: 2.0                        # this many std of wheel noise must fit under the wheel limit
    min_scale: 0.2                           # slowest design allowed, as a share of the paper's bandwidth
    max_sensitivity: 0.2                     # largest |S| at the reference's rate: disturbances there are attenuated at least 1/this
  wheel_radius_m: 0.033                      # wheel radius R (m); never the paper's 0.7 typo
  wheelbase_m: 0.105                         # distance between the wheels L (m), measured per robot
  wheel_speed_limit_rad_s: null              # saturation of each commanded wheel speed (rad/s); null: the servo map's range, the slowest of both wheels' ends in both directions
  saturation: feedback                       # how a wheel pair over the limit is fitted: feedback (keep the reference's pair, scale the feedback's share), turn_first (keep u1, cut the turn u2), clip (each wheel), curvature (scale both), shift (keep u2, cut u1: earlier versions)
  saturation_tracking_s: 0.0                 # back-calculation time of the speed u1 (s): the dynamic extension moves towards the achieved u1 with this time constant; 0: at once
  reference_headroom: 0.8                    # share of the wheel limit a reference may use; the rest is feedback's
  max_curvature_per_m: 20.0                  # largest commanded path curvature |u2 / u1| (1/m): no spinning on the spot
  min_speed_m_s: 0.02                        # speed scale of the regularised gain matrix and the held heading (m/s)
  speed_source: commanded                    # speed in the gain matrix: the controller's own u1, or |v_hat| (eq. 32)
  start_speed_m_s: 0.002                     # the robot waits at rest until the reference is this fast (or has moved 1 cm): servos barely move at lower speeds, and the observers settle
  start_blend_s: 5.0                         # shortest time over which the start offset fades out of the reference (s)
  start_blend_speed_m_s: 0.02                # fastest the start offset may fade (m/s); longer fades for larger offsets
  latency_s: 0.0                             # measurement age assumed when a step does not give one (s)
  predict_latency: true                      # predict the estimates over the measurement age (off: the paper)
  feedback: estimated                        # position fed to the compensator: the measurement (eq. 33) or the observer's
  servo:                                     # Measured transfer tables of both wheels (PULSOUT units -> rad/s, forward positive)
    left_pulses: [650, 660, 670, 680, 690, 700, 710, 720, 730, 740, 750, 760, 770, 780, 790, 800, 810, 820, 830, 840, 850] # left wheel (P13) table: pulse widths, 2 us units
    left_speeds_rad_s: [-4.9413, -4.8901, -4.8086, -4.6803, -4.4805, -4.1757, -3.724, -3.0831, -2.2277, -1.1747, 0.0, 1.1747, 2.2277, 3.0831, 3.724, 4.1757, 4.4805, 4.6803, 4.8086, 4.8901, 4.9413] # left wheel speed at each pulse width, forward positive (rad/s)
    right_pulses: [650, 660, 670, 680, 690, 700, 710, 720, 730, 740, 750, 760, 770, 780, 790, 800, 810, 820, 830, 840, 850] # right wheel (P12) table: pulse widths, 2 us units
    right_speeds_rad_s: [4.9413, 4.8901, 4.8086, 4.6803, 4.4805, 4.1757, 3.724, 3.0831, 2.2277, 1.1747, -0.0, -1.1747, -2.2277, -3.0831, -3.724, -4.1757, -4.4805, -4.6803, -4.8086, -4.8901, -4.9413] # right wheel speed at each pulse width, forward positive (rad/s)
    left_lag_s: 0.06                         # left wheel's first-order lag (s), as gpibot calibrate servos measures it; the plant of gpibot replay --plant
    right_lag_s: 0.06                        # right wheel's first-order lag (s); see left_lag_s
trajectory:                                  # Which reference, and its parameters
  kind: rose
  centre_m: [0.75, 0.75]
  ramp_s: 10.0                               # time for the closed curves to accelerate from rest to full rate (s)
  rose:                                      # The rose of section 4.3 (m, rad/s, rad)
    amplitude_m: 0.6
    omega_rad_s: 0.05
    eta_rad: 0.0
  lemniscate:                                # A figure eight 2A wide and A tall (m, rad/s)
    amplitude_m: 0.6
    omega_rad_s: 0.1
  circle:                                    # A counter-clockwise circle (m, rad/s)
    radius_m: 0.5
    omega_rad_s: 0.15
  line:                                      # A straight rest-to-rest move (m, s)
    start_m: [0.25, 0.5]
    end_m: [1.25, 1.0]
    t1_s: 2.0
    t2_s: 40.0
arena_m: [0.0, 1.5, 0.0, 1.5]                # x_min, x_max, y_min, y_max the reference must stay in (m)
camera:                                      # Where frames come from and how old they may be
  source: sim://                             # camera: device (0, /dev/video2), video file, image folder, or sim:// (the synthetic camera filming the simulated robot)
  width: 352                                 # requested width, px
  height: 288                                # requested height, px
  fps: 30.0                                  # frame rate, Hz
  floor: ''                                  # floor calibration file (gpibot calibrate floor); empty only for sim://, which uses the synthetic camera's true calibration
  tracker: ''                                # tracker config file (configs/tracker_*.yaml); empty: the default ArUco marker, or for sim:// the marker the synthetic camera draws
  latency_s: auto                            # age a frame already has when the host receives it (exposure, transfer), added to each measurement's age (s); auto: measured by a short step of the robot in the start sequence
  latency_source: config                     # how a number in latency_s was found, as the run reports it: config (typed in), screen flash (gpibot camera latency writes it), robot step (a run's measurement copied); with latency_s auto, config
  max_age_s: 0.25                            # a measurement older than this when the controller runs is not used (s)
  backend: auto                              # a live camera's OpenCV backend; auto: v4l2 on Linux, dshow on Windows (msmf can take tens of seconds to open), avfoundation on macOS
  fourcc: ''                                 # a live camera's pixel format, e.g. MJPG (many webcams give 30 fps at 1280x720 only in MJPG); empty: the driver's choice
  exposure: null                             # a live camera's exposure (s), mapped to the backend's units and read back; null: leave it
  auto_exposure: null                        # a live camera's auto-exposure, read back; false keeps the rate in dim light; null: leave it
link:                                        # How the host talks to the robot
  url: fakebot://                            # serial device (/dev/ttyUSB0, /dev/rfcomm0, COM5) or URL (socket://, fakebot://)
  baud: 9600
  pacing: auto                               # stream: a frame every frame_interval_s (full duplex); answer: two frames after each reply (the echoing programming port); auto: stream until an echo is seen
  frame_gap_s: 0.0002                        # idle line between streamed frames (s): keeps the host's writes below the line rate, so no buffer on the way fills up
  stream_lead_s: 0.012                       # stream mode: keep this much of the stream written ahead (s), so a host late by up to this much (a thread waiting for the GIL) leaves no gap for the Stamp's short SERIN timeout
  turnaround_s: 0.001                        # answer mode: answer a reply no sooner than this after it arrives (s)
  resend_s: 0.08                             # answer mode: send anyway after this long without sending (s)
  late_s: 0.1                                # acks slower than this are late
  lost_s: 0.6                                # a frame neither acknowledged nor superseded this long after sending is lost (s); more than the longest round trip (2 x 100 ms latency + a loop)
  command_timeout_s: 0.5                     # send stop if the program does not call send() for this long
  handshake_timeout_s: 2.0
  reconnect_s: 0.5                           # between reopen attempts
  close_timeout_s: 0.3                       # on close, keep sending stop until acknowledged, at most this long
  trims: []                                  # (left, right) servo trims, PULSOUT units -50..50, that the controller's servo tables assume are stored in the robot (a calibration fragment names them; `gpibot run` stores them at connect, `gpibot link trim PORT --from FILE` too); empty: not stated
  dtr: false                                 # assert DTR and RTS; false because DTR resets a Stamp on its programming port
  wiring: auto                               # how the robot's firmware reaches this host: bluetooth (the eb500 on P0/P1, Eb500 = 1) or cable (the programming port, RxPin = TxPin = 16, Eb500 = 0); auto: from the url (/dev/rfcomm*, /dev/*Bluetooth*: bluetooth; /dev/ttyUSB*, /dev/ttyACM*, /dev/*usbserial*: cable; fakebot:// with echo=1: cable, without: bluetooth; otherwise not checked). `gpibot firmware flash` flashes it, and the handshake refuses firmware flashed for the other
  watchdog_loops: 0                          # the firmware's WatchdogLoops this host expects (loops without a good frame before the Stamp stops the wheels); 0: whatever it has
safety:                                      # When the loop stops the robot, and how it starts
  lost_tracking_s: 1.0                       # stop if no frame has given a position for this long (s)
  lost_link_s: 0.5                           # stop if the port is gone or nothing was acknowledged for this long (s)
  link_check_round_trips: 5                  # stop-command round trips the link must complete before the start
  detect_frames: 5                           # consecutive frames that must find the robot before the start
  detect_timeout_s: 5.0                      # give up if the robot is not found within this long (s)
  clutch_s: 0.5                              # hold still, tracked, this long before go (s)
  max_still_motion_m: 0.02                   # largest movement of the robot allowed while held still (m)
log:                                         # The session log (MCAP)
  path: sessions/{start}.mcap                # where to write; {start} becomes the UTC start time; empty: no log
  video: false                               # also store every camera frame (JPEG)
  flush_s: 0.5                               # close a chunk this often: a crash loses at most this much (s)
sim:                                         # The simulated bench behind sim:// and fakebot://: the true robot, where it is put down, the scene the synthetic camera films, and the fake robot's firmware and faults
  robot:                                     # The true robot, deliberately not the controller's nominal model (configs/boebot.yaml)
    wheel_radius_left_m: 0.0334              # m
    wheel_radius_right_m: 0.0329             # m
    wheelbase_m: 0.106                       # distance between the wheels' contact points (m)
    left:                                    # One continuous-rotation servo's true transfer curve and lag
      stop_pulse: 752.0                      # pulse width that really stops it (2 us units); 750 when trimmed
      top_speed_rad_s: 5.1                   # wheel speed at the ends of the range (rad/s); 48 RPM = 5.03
      reverse_scale: 0.97                    # backward top speed relative to forward
      softness_units: 42.0                   # tanh scale of the curve (2 us units)
      deadband_units: 2.0                    # half-width around the stop pulse with no motion (2 us units)
      lag_s: 0.06                            # first-order lag (s)
    right:                                   # One continuous-rotation servo's true transfer curve and lag
      stop_pulse: 747.5                      # pulse width that really stops it (2 us units); 750 when trimmed
      top_speed_rad_s: 4.85                  # wheel speed at the ends of the range (rad/s); 48 RPM = 5.03
      reverse_scale: 1.02                    # backward top speed relative to forward
      softness_units: 42.0                   # tanh scale of the curve (2 us units)
      deadband_units: 2.0                    # half-width around the stop pulse with no motion (2 us units)
      lag_s: 0.07                            # first-order lag (s)
    slip_std: 0.02                           # std of the multiplicative ground-speed noise per wheel
    slip_time_s: 0.3                         # correlation time of the slip noise (s)
  placement_error: [0.005, -0.004, 0.03]     # robot's start pose minus the trajectory's start pose (m, m, rad)
  seed: 0                                    # seeds the robot's slip noise
  frame_delay_s: 0.03                        # a rendered frame reaches the host this long after its exposure (camera latency, s); the loop is not told it, and measures it
  camera_buffers: 1                          # frames the simulated camera's driver queues, handed out oldest first (V4L2's default is 4); the loop finds the stale ones
  low_light_fps: 0.0                         # the rate the simulated camera's auto-exposure has fallen to (Hz) while it still reports camera.fps; 0: camera.fps
  field_of_view_m: 2.05                      # floor width the image spans (m): the 1.5 m arena plus a margin (docs/run.md, tools/scene_margins.py)
  camera_xy_m: [0.75, 0.75]                  # floor point under the lens (m)
  marker_size_m: 0.1                         # side of the marker on the robot (m) (docs/run.md, tools/scene_margins.py)
  marker_dictionary: apriltag_36h11          # fiducial family of the marker on the robot; an AprilTag, which AprilTag 3 reads in the hard preset where OpenCV loses a 4x4_50 in 1 frame of 10 (docs/vision.md)
  marker_supersample: 2                      # antialiasing inside the robot's footprint; 8 renders a frame about 3x slower than 2 (docs/run.md, tools/render_cost.py)
  render_process: true                       # render the synthetic camera in a child process, off the loop's interpreter lock (same frames; false: in the capture thread)
  robot_process: auto                        # where the fake robots (firmware interpreters and plants) run in real time: always: in one child process, off the loop's interpreter lock, each reached through a loopback socket; never: in this process, through fakebot:// ports; auto: the child process for two robots or more (one robot starts faster in this process, and does not need it)
  calibration: rendered                      # rendered: calibrate camera and floor from rendered board views, as a user would (seconds at start, real calibration error); exact: the renderer's model
  corner_refinement: auto                    # tracker corner refinement on the synthetic frames (when camera.tracker is empty): auto is AprilTag 3 with the template refinement for an AprilTag; contour, subpix and edge read with OpenCV's decoder (docs/vision.md)
  roi_half_px: 24                            # tracker search window half-size around the prediction, px at 352 px wide (scaled with the image width: the marker grows with it)
  camera_preset: default                     # the synthetic camera's conditions: hard is an ordinary indoor webcam (noise, blur, uneven and changing light, a full 1/30 s exposure; docs/vision.md)
  port_drives: []                            # a group's crossed cables: port K (robots[K-1].port) drives the simulated robot the K-th entry names (1..N; it wears that robot's tag), e.g. [3, 2, 1]; empty: each port its own robot
  firmware:                                  # What the fake robot's Stamp runs, and how it is wired to the host
    source: ''                               # PBASIC 2.5 file the fake robot runs; empty: the shipped firmware/gpibot.bs2
    overrides: []                            # CON values replaced by name before the program is loaded, as NAME=VALUE (e.g. [TrimL=3, SerinMs=80])
    echo: false                              # programming port (P16): every byte the host sends comes straight back
    connected_pin: 5                         # the eb500's connection status, high while the host's link is open, on this pin; -1: not wired
  faults:                                    # Seeded fault injection
    seed: 0
    corrupt: 0.0                             # one bit flipped
    drop: 0.0                                # byte lost
    delay_s: 0.0                             # extra one-way latency (s)
    jitter_s: 0.0                            # std of the extra one-way latency (s), drawn per write and per reply; never below zero, and bytes keep their order
    burst_s: 0.0                             # bytes are delivered in bursts on this grid (s), as a Bluetooth stack coalesces them (0: as they come)
    connect_after_s: 0.0                     # the eb500's connection comes up this long after start (pairing); until then its status pin is low and the bytes either way are lost
    disconnect_every_s: 0.0                  # transports drop the link this often (0: never)
    disconnect_for_s: 0.5
    disconnect_from: open                    # the drops count from the first port open, or from the first command other than stop the robot applies
    brownout_at_s: 0.0                       # the Stamp resets once, this long after the robot first drives (s), as weak batteries do when the servos start: the firmware restarts with its RAM cleared (0: never)
group:                                       # How N robots share the arena: their references and what a fault does to the others
  kind: none                                 # none: every robot on the trajectory section's reference (or its own); phase, formation, swap: the group references (docs/group_references.md)
  edge_margin_m: null                        # room every group reference keeps from the arena's edge (m); null: the safety layer's edge distance plus its projection distance
  phase:                                     # Each robot on its own curve, in its own cell of the arena (m)
    spacing_m: null                          # smallest gap between the curves of two neighbouring cells (m); each curve keeps half of it from its cell's sides; null: the group's clearance
  formation:                                 # A regular polygon of robots about a virtual centre moving on the base curve (m)
    spacing_m: null                          # distance between neighbouring robots of the polygon (m); null: the group's clearance
  swap:                                      # Robots on a circle exchanging places through its centre (m, s)
    radius_m: null                           # radius of the circle about the arena's centre (m); null: the largest that keeps the group's edge margin from the arena's edge
    start_s: 2.0                             # time at which every robot leaves its place (s)
    move_s: 40.0                             # time each rest-to-rest move to the opposite point takes (s)
    path: roundabout                         # roundabout: each robot goes half-way round the centre counter-clockwise, passing it at inner_radius_m, so that all give way to the same side; straight: each robot through the centre, all meeting there at once
    inner_radius_m: null                     # roundabout: closest a robot's path comes to the centre, at mid-move (m); null: the smallest at which neighbours on schedule stay the safety layer's pair distance (safety distance plus two projection distances) apart (one robot: as if two), at most radius_m
  safety:                                    # The safety layer of a group (the config section ``group.safety``)
    method: gpibot                           # gpibot: wheel speeds in the QP, wheel limit inside it, edges on the centres; robotarium: Wang, Ames and Egerstedt's single-integrator QP on projected points, then the wheel limit; off: no safety layer
    safety_distance_m: 0.25                  # closest two robot centres may come (m)
    edge_distance_m: null                    # closest a robot centre may come to the arena's edge (m); null: half of safety_distance_m, a robot's own share of a pair's distance
    margin_m: 0.01                           # allowance for what the layer cannot see (m): the tag's position and heading errors, the servos' lag behind a changed input; the layer keeps its barrier points safety_distance_m + margin_m + 2 x projection_distance_m apart
    projection_distance_m: 0.05              # how far ahead of each robot its barrier point is (m); the pair barrier is at safety_distance_m + margin_m + twice this
    gain_per_s: 2.0                          # gpibot: barrier rate gamma in dh/dt >= -gamma h (1/s); keep it at most the frame rate
    robotarium_gain: 100.0                   # robotarium: gamma in dh/dt >= -gamma h^3 (h in m^2 for pairs, m for edges), Robotarium's default
    pass_on_right: 0.3                       # gpibot: while a certificate binds, each robot closing on another also aims sideways to pass it on the right, at this share of the closing speed (more at closer range): symmetric swaps would otherwise stop in a deadlock; 0: off
    activation_distance_m: null              # pairs of barrier points farther apart than this are left out of the QP (m); null: derived from the wheel limit and the gain, the distance beyond which no wheel speeds within the limit can make a pair's certificate bind
    solver: quadprog                         # QP solver: quadprog (dense active set, exact), clarabel (interior point), osqp (ADMM, polished)
  on_fault: hold                             # hold: a robot that faults stops and the others keep clear of it; stop-all: every robot stops
  roll_call: true                            # before go, each port turns its robot a few degrees and back, and the camera must see that robot's tag turn and no other: crossed cables or tags are found before anything drives (docs/group.md); false: skip it (saves about 0.75 s a robot)
robots: []                                   # several robots under the one camera, robot 1 first (docs/group.md); empty: one robot, link.url and the tag the tracker is set for
duration_s: 30.0                             # run this long after go (s); 0: the trajectory's horizon
settle_s: 5.0                                # tracking errors in the summary count from this time after go (s)
time_quantum_s: 0.0009765625                 # controller times and ages are rounded to this; a power of two (s), 0: off
realtime_priority: 10                        # SCHED_FIFO priority of the control, link and capture threads from the link check on, where permitted (root, CAP_SYS_NICE or an rtprio limit; else normal, with a message); below the IRQ threads' 50; 0: normal scheduling
