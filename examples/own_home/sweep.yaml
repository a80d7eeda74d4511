grid:                       # the robot's speed, with the flat's fitted next-object model
  robot_speed: [0.5, 1.0]
set: {max_time: 60}
trajectories: 4             # sampled from the generated routines on the flat
seed: 0
envs: home.json             # relative to this file
approaches: [jaxplace]
next_model: next_model.json # the flat's counted model (docs/next-object.md)
