grid:                       # every combination of these values
  robot_speed: [0.4, 0.8, 1.2]
  follow_distance: [0.5, 1.5]
  n_max: [2, 4]
set: {max_time: 300}        # settings fixed for the whole sweep (optional)
trajectories: 128           # per combination, the same for every combination (or 'real')
seed: 0
envs: home_0,home_3         # built-in names or files, or a folder (relative to the config file)
approaches: [jaxplace, follower, oracle]
dynamics: kinematic         # a backend of jaxplace.sim.dynamics.BACKENDS
interaction: generated      # training data of I, as evaluate --interaction NAME (optional)
