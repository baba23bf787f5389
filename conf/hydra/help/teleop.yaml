# handkit-teleop --help (conf/teleop.yaml selects it; its groups live in conf/teleop/, typed without
# that prefix). tests/test_app_help.py checks that it lists every group with all its options.
app_name: handkit-teleop
header: |
  handkit-teleop: drive the simulated robot (MuJoCo) from a pilot's hand stream through the mapping
  and the IK, score the run and write runs/teleop/<date>_<scenario>_<pilot>/.

  Usage: handkit-teleop [group=option ...] [key=value ...]      (-m: a sweep over comma lists)
    handkit-teleop scenario=circle pilot=scripted robot=baxter_inspire
    handkit-teleop scenario=box_carry pilot.dropouts='[{start_s: 3, end_s: 12}]'
    handkit-teleop pilot=recorded pilot.path=stream.jsonl
    handkit-teleop -m mapping.kp=0.5,1,2                      # gain sweep
footer: |
  handkit-teleop --cfg job [overrides] prints the composed config only; --hydra-help: Hydra's own options.
template: |
  ${hydra.help.header}
  == Config groups (group=option) ==
  scenario:   box_carry, circle, cup_insertion, figure8, gestures, square
  pilot:      capture, closed_loop, dataset, recorded, scripted
  robot:      baxter_inspire, ur5_inspire
  mapping:    default, paper_b
  benchmark:  default
  paths:      default

  == Settings often changed (key=value) ==
  seed=0  scenario.duration_s=S  pilot.noise_mm=MM  mapping.kp=K  render=true

  == Config ==
  $CONFIG
  ${hydra.help.footer}
