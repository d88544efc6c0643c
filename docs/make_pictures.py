"""Regenerate the pictures of the README (``docs/img/``) from the shipped configs: ``make
pictures``.

Each picture is the figure the tool itself writes, from one command (listed below), shrunk to
a web size (at most 1100 px wide, 128 colours: each file < 300 KB). The GIF keeps the size
animate draws it at (about 1200 px wide: its labels stay readable); its frame rate keeps it
under 300 KB.

  fig10.png       ackermann simulate                                   (closed_loop.png)
  fig11.png       ackermann simulate obstacles=dense plant=dynamic asymmetry=asymmetric
  fig12.png       ackermann sweep friction=0.2,0.4,0.6,0.8,0.9 plant=dynamic surface=table5
  fig8.png        ackermann train-residual                             (fig8.png)
  population.png  ackermann sweep --batch --samples 256 ... (population_scatter.png)
  run.gif         ackermann animate <the fig11 run> --speed 10 --fps 3  (animation.gif)
  lane_change.png ackermann simulate scenario=double_lane_change asymmetry=asymmetric
                  controller=lqr                                       (double_lane_change.png)
  step_steer.png  ackermann simulate scenario=step_steer asymmetry=asymmetric  (step_steer.png)

Run: ``python docs/make_pictures.py`` (about two minutes on two cores), or only some:
``python docs/make_pictures.py fig10.png run.gif`` (runs only the commands they need).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from PIL import Image, ImageSequence

HERE = Path(__file__).resolve().parent
OUT = HERE / "img"
MAX_WIDTH = 1100
GIF_MIN_WIDTH = 900  # [px] narrower, the animation's 8-pt labels blur
LIMIT = 300_000  # [bytes] a picture of the README


def ackermann(*args: str, env: dict[str, str]) -> None:
    exe = Path(sys.executable).parent / "ackermann"
    print("$ ackermann " + " ".join(args), flush=True)
    subprocess.run([str(exe), *args], check=True, env=env, stdout=subprocess.DEVNULL)


def shrink_png(src: Path, name: str) -> Path:
    image = Image.open(src).convert("RGB")
    if image.width > MAX_WIDTH:
        image = image.resize(
            (MAX_WIDTH, round(image.height * MAX_WIDTH / image.width)), Image.Resampling.LANCZOS
        )
    dest = OUT / name
    image.quantize(colors=128, dither=Image.Dither.NONE).save(dest, optimize=True)
    return dest


def shrink_gif(src: Path, name: str) -> Path:
    """The animation at the size animate draws it (never resampled: a scaled GIF is larger
    and blurred), with fewer colours while over LIMIT."""
    dest = OUT / name
    frames = [f.convert("RGB") for f in ImageSequence.Iterator(Image.open(src))]
    if frames[0].width < GIF_MIN_WIDTH:
        raise SystemExit(f"{src}: {frames[0].width} px wide, under {GIF_MIN_WIDTH}: unreadable")
    for colors in (64, 32, 16):
        palette = frames[len(frames) // 2].quantize(colors=colors, dither=Image.Dither.NONE)
        images = [f.quantize(palette=palette, dither=Image.Dither.NONE) for f in frames]
        images[0].save(
            dest,
            save_all=True,
            append_images=images[1:],
            duration=Image.open(src).info.get("duration", 250),
            loop=0,
        )
        if dest.stat().st_size <= LIMIT:
            break
    return dest


PICTURES = (
    "fig10.png",
    "fig11.png",
    "fig12.png",
    "fig8.png",
    "population.png",
    "run.gif",
    "lane_change.png",
    "step_steer.png",
)


def main() -> None:
    parser = argparse.ArgumentParser(description="Regenerate the README's pictures.")
    parser.add_argument(
        "names",
        nargs="*",
        choices=[[], *PICTURES],
        metavar="NAME",
        help=f"only these ({', '.join(PICTURES)}; default all)",
    )
    wanted = set(parser.parse_args().names or PICTURES)
    OUT.mkdir(exist_ok=True)
    made = []
    with tempfile.TemporaryDirectory() as tmp:
        t = Path(tmp)
        env = {**os.environ, "ACKERMANN_RESULTS": str(t / "results")}
        if "fig10.png" in wanted:
            ackermann("simulate", f"hydra.run.dir={t / 'fig10'}", env=env)
            made.append(shrink_png(t / "fig10" / "closed_loop.png", "fig10.png"))
        if wanted & {"fig11.png", "run.gif"}:  # the animation is of this run
            ackermann(
                "simulate",
                "obstacles=dense",
                "plant=dynamic",
                "asymmetry=asymmetric",
                f"hydra.run.dir={t / 'fig11'}",
                env=env,
            )
            if "fig11.png" in wanted:
                made.append(shrink_png(t / "fig11" / "closed_loop.png", "fig11.png"))
        if "fig12.png" in wanted:
            ackermann(
                "sweep",
                "friction=0.2,0.4,0.6,0.8,0.9",
                "plant=dynamic",
                "surface=table5",
                "hydra/launcher=joblib",
                f"hydra.sweep.dir={t / 'fig12'}",
                env=env,
            )
            made.append(shrink_png(t / "fig12" / "fig12_lateral_acceleration.png", "fig12.png"))
        if "fig8.png" in wanted:
            ackermann(
                "train-residual", f"output={t / 'net.pt'}", f"hydra.run.dir={t / 'fig8'}", env=env
            )
            made.append(shrink_png(t / "fig8" / "fig8.png", "fig8.png"))
        if "population.png" in wanted:
            ackermann(
                "sweep",
                "--batch",
                "--samples",
                "256",
                "obstacles=dense",
                "plant=dynamic",
                "surface=table5",
                "friction=interval(0.2,0.9)",
                "asymmetry.steer_misalignment_deg=interval(-2,2)",
                "asymmetry.rear_stiffness_right=interval(0.6,1)",
                f"hydra.sweep.dir={t / 'population'}",
                env=env,
            )
            made.append(shrink_png(t / "population" / "population_scatter.png", "population.png"))
        if "lane_change.png" in wanted:
            ackermann(
                "simulate",
                "scenario=double_lane_change",
                "asymmetry=asymmetric",
                "controller=lqr",
                f"hydra.run.dir={t / 'lane_change'}",
                env=env,
            )
            made.append(shrink_png(t / "lane_change" / "double_lane_change.png", "lane_change.png"))
        if "step_steer.png" in wanted:
            ackermann(
                "simulate",
                "scenario=step_steer",
                "asymmetry=asymmetric",
                f"hydra.run.dir={t / 'step_steer'}",
                env=env,
            )
            made.append(shrink_png(t / "step_steer" / "step_steer.png", "step_steer.png"))
        if "run.gif" in wanted:
            ackermann(
                "animate",
                str(t / "fig11"),
                "--speed",
                "10",
                "--fps",
                "3",
                "--output",
                str(t / "run.gif"),
                env=env,
            )
            made.append(shrink_gif(t / "run.gif", "run.gif"))
    for path in made:
        size = path.stat().st_size
        print(
            f"{path.relative_to(HERE.parent)}: {size / 1000:.0f} KB"
            + ("  (over 300 KB)" if size > LIMIT else "")
        )


if __name__ == "__main__":
    main()
