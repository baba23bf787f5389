"""``handkit-teleop``: drive a simulated robot from a pilot stream and score it (SPEC §6, ROBOT.md §5).

    handkit-teleop scenario=circle pilot=scripted robot=baxter_inspire
    handkit-teleop -m mapping.kp=0.5,1,2
    handkit-teleop -m pilot.noise_mm=0,2,5 seed=0,1,2
    handkit-teleop scenario=box_carry pilot.dropouts='[{start_s: 3, end_s: 12}]'
    handkit-teleop pilot=recorded pilot.path=stream.jsonl
    handkit-teleop pilot=closed_loop pilot.ckpt_path=runs/.../checkpoints/last.ckpt [pilot.detector=det.ckpt]
    handkit-teleop pilot=capture pilot.source=clip.mp4 pilot.backend=mediapipe
    handkit-teleop scenario=gestures mapping.mode=semantic pilot=closed_loop pilot.classifier=cls.ckpt
    handkit-report teleop runs/teleop/multirun/<time> --out reports/

The run itself is :func:`handkit.teleop.run.teleop` (what it writes: its module notes); the pilots
are :mod:`handkit.teleop.streams`' registry. MuJoCo, torch and the capture chain are imported when
a run starts, so ``--help`` answers at once.
"""

from __future__ import annotations

from omegaconf import DictConfig

from handkit.cli.app import hydra_app
from handkit.config import register_resolvers
from handkit.outputs import exit_cleanly_on_sigterm

register_resolvers()


@hydra_app("teleop")
def main(cfg: DictConfig) -> None:
    from handkit.teleop.run import teleop

    exit_cleanly_on_sigterm()
    teleop(cfg)


if __name__ == "__main__":
    main()
