"""A diagnostic of the one-shot gap (issue 40; not a change of the method or the world): the
learned stage's first step on Mitsuba renders whose object is a rough plastic (a specular
coat over the texture, as SAPIEN's default material has) in place of the world's Lambertian.

    .venv/bin/python results/servo/experiments/mitsuba_material.py CKPT \
        --out results/servo/worlds/estimate_seed0d_ycb6_mitsuba_roughplastic.csv

The same pairs as ``bench-estimate --episodes '[ycb6.json]' --rolls '[1]' --world mitsuba``.
"""

import argparse

from wbvs_lightning.experiments import bench_estimate
from wbvs_lightning.sim import mitsuba_scene


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("ckpt")
    parser.add_argument("--alpha", type=float, default=0.3, help="the coat's roughness")
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    lambertian = mitsuba_scene.MitsubaScene._mesh

    def plastic_mesh(self, asset, T_world_object):
        original_load = self.mi.load_dict

        def load_dict(spec, *rest, **kwargs):
            bsdf = spec.get("bsdf") if isinstance(spec, dict) else None
            if bsdf and spec["type"] == "obj" and bsdf["type"] == "diffuse":
                spec = dict(spec)
                spec["bsdf"] = {
                    "type": "roughplastic",
                    "alpha": args.alpha,
                    "diffuse_reflectance": bsdf["reflectance"],
                }
            return original_load(spec, *rest, **kwargs)

        self.mi.load_dict = load_dict
        try:
            return lambertian(self, asset, T_world_object)
        finally:
            self.mi.load_dict = original_load

    mitsuba_scene.MitsubaScene._mesh = plastic_mesh
    errors = bench_estimate.first_step_errors(args.ckpt, ["ycb6.json"], [1], world="mitsuba")
    errors.to_csv(args.out, index=False)
    print(bench_estimate.summary(errors).to_string())


if __name__ == "__main__":
    main()
