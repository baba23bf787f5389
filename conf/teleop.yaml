# handkit-teleop: pilot stream -> mapping (SPEC §6) -> DLS IK -> MuJoCo servo loop -> scores (ROBOT.md §5).
#   handkit-teleop scenario=circle pilot=scripted robot=baxter_inspire
#   handkit-teleop -m mapping.kp=0.5,1,2                      # gain sweep
#   handkit-teleop -m pilot.noise_mm=0,2,5 seed=0,1,2         # noise sweep over seeds
#   handkit-teleop scenario=box_carry pilot.dropouts='[{start_s: 3, end_s: 12}]'
#   handkit-teleop pilot=recorded pilot.path=stream.jsonl
#   handkit-teleop pilot=closed_loop pilot.ckpt_path=runs/.../checkpoints/last.ckpt
# Groups live in conf/teleop/ (robot, scenario, pilot, mapping, benchmark), found through the search path.
defaults:
  - robot: baxter_inspire
  - scenario: circle
  - pilot: scripted
  - mapping: default
  - benchmark: default
  - paths: default
  - hydra: default
  - override hydra/help: teleop
  - _self_

hydra:
  searchpath:
    - file://${handkit_conf_dir:}/teleop

experiment_name: ${scenario.name}_${pilot.name}
seed: 0
render: false          # write a few PNG frames of the robot (headless MUJOCO_GL=egl or osmesa)
render_frames: 4
render_size: [320, 240]  # width, height px
mapping:
  arms: ${robot.arms}  # the mapping drives every arm of the robot
