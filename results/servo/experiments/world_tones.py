"""The object's brightness and colour in the two worlds on the same views (issue 40; a
diagnostic): every fourth target view of ``ycb6.json``, rendered by SAPIEN and by Mitsuba,
over the pixels both worlds' masks give the object.

    .venv/bin/python results/servo/experiments/world_tones.py > results/servo/worlds/tones_ycb6.txt

Per view: the mean and spread of the grey level (0-255) in each world, Mitsuba's channel
means over SAPIEN's (red, green, blue), and each world's sharpness: the mean Sobel gradient of
the grey level over its spread, 3 px inside the silhouette (the same in both worlds for the
same texture; lower where an image is softer).
"""

import cv2
import numpy as np

from wbvs_lightning.servo.episodes import load_episodes, resolve_episodes_path
from wbvs_lightning.sim.worlds import world_per_object


def sharpness(rgb: np.ndarray, inside: np.ndarray) -> float:
    """The mean gradient magnitude of the grey level over ``inside`` pixels, over its spread."""
    grey = rgb.astype(np.float32).mean(axis=2)
    gradient = np.hypot(cv2.Sobel(grey, cv2.CV_32F, 1, 0), cv2.Sobel(grey, cv2.CV_32F, 0, 1))
    return float(gradient[inside].mean() / grey[inside].std())


def main() -> None:
    episodes, config = load_episodes(resolve_episodes_path("ycb6.json"), None)
    worlds = {kind: world_per_object(kind, config) for kind in ("sapien", "mitsuba")}
    print(
        "episode object sapien_mean sapien_sd mitsuba_mean mitsuba_sd ratio_r ratio_g ratio_b"
        " sapien_sharpness mitsuba_sharpness"
    )
    for episode in episodes[::4]:
        views = {}
        for kind, world_of in worlds.items():
            scene = world_of(episode.object_id)
            scene.stage(episode.perturbation)
            views[kind] = scene.render(np.asarray(episode.q_target))
        both = views["sapien"].mask & views["mitsuba"].mask
        sapien, mitsuba = (views[k].rgb[both].astype(np.float64) for k in ("sapien", "mitsuba"))
        grey_s, grey_m = sapien.mean(axis=1), mitsuba.mean(axis=1)
        ratios = mitsuba.mean(axis=0) / sapien.mean(axis=0)
        inside = cv2.erode(both.astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
        sharp = [sharpness(views[k].rgb, inside) for k in ("sapien", "mitsuba")]
        print(
            f"{episode.id} {episode.object_id} {grey_s.mean():.1f} {grey_s.std():.1f} "
            f"{grey_m.mean():.1f} {grey_m.std():.1f} "
            + " ".join(f"{r:.2f}" for r in ratios)
            + f" {sharp[0]:.3f} {sharp[1]:.3f}"
        )


if __name__ == "__main__":
    main()
