"""The paper's MLP h trained alone on a fit's fixed features (issue 41's probe).

    .venv/bin/python results/training/experiments/mlp_on_fixed_features.py \
        --ckpt runs/main_anchor50_seed0/version_0/checkpoints/best.ckpt --steps 2000 \
        --hidden 1024 --lambda-geo 1.0 --geo-scale 0.82 [--raw]

The main job's data (``sweeps/centering.yaml``) and its every-pair batches; features are the
fit's orthonormal points (``--raw``: its extractor's output before them). AdamW, one-cycle
rate 1e-3. Prints the validation median rotation error of the MLP h (descent, 8 starts) and
of the fit's own group h on the same pairs.
"""

import argparse
import time

import torch

from wbvs_lightning.experiments.lightning import CLI_KWARGS, WBVSCLI
from wbvs_lightning.geometry import quaternion_angle
from wbvs_lightning.inference import estimate_relative_pose
from wbvs_lightning.models.equivariant import (
    batch_to_image_pairs,
    equivariance_loss,
    geodesic_loss,
    pose_magnitude,
)
from wbvs_lightning.nets import MLPTransformer
from wbvs_lightning.runs import load_run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ckpt", required=True)
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--hidden", type=int, default=1024)
    parser.add_argument("--lambda-geo", type=float, default=1.0)
    parser.add_argument("--geo-scale", type=float, default=1.0)
    parser.add_argument("--raw", action="store_true")
    args = parser.parse_args()
    torch.manual_seed(0)
    model = load_run(args.ckpt).model.eval()
    features = model.extractor if args.raw else model.features
    cli = WBVSCLI(**CLI_KWARGS, run=False, args=["-c", "sweeps/centering.yaml"])
    data = cli.datamodule
    data.prepare_data()
    data.setup("fit")
    h = MLPTransformer(model.extractor.feature_dim, hidden_dim=args.hidden)
    optimizer = torch.optim.AdamW(h.parameters(), lr=1e-3, weight_decay=1e-4)
    schedule = torch.optim.lr_scheduler.OneCycleLR(
        optimizer, max_lr=1e-3, total_steps=args.steps, pct_start=max(0.05, 2 / args.steps)
    )
    start, step = time.time(), 0
    while step < args.steps:
        for batch in data.train_dataloader():
            with torch.no_grad():
                f = features(torch.cat([batch["image_src"], batch["image_tar"]]))
            pairs = batch_to_image_pairs(batch, centred=True)
            f_src, f_tar, pose = f[pairs["src"]], f[pairs["tar"]], pairs["pose"]
            moved = h(f_src, pose)
            geo = geodesic_loss(f_src, moved, pose_magnitude(pose, 1.0), args.geo_scale)
            loss = equivariance_loss(f_tar, moved) + args.lambda_geo * geo
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            schedule.step()
            step += 1
            if step >= args.steps:
                break
    mlp, group = [], []
    for batch in data.val_dataloader():
        with torch.no_grad():
            f_src, f_tar = features(batch["image_src"]), features(batch["image_tar"])
            g_src, g_tar = model.features(batch["image_src"]), model.features(batch["image_tar"])
        for errors, estimate in [
            (mlp, estimate_relative_pose(h, f_src, f_tar, True)),
            (group, model.pose_from_features(g_src, g_tar)),
        ]:
            errors.append(quaternion_angle(estimate[:, 3:], batch["pose"][:, 3:]).rad2deg())
    print(
        f"{vars(args)}: MLP h median {torch.cat(mlp).median():.1f} deg, the fit's group h "
        f"{torch.cat(group).median():.1f} deg ({time.time() - start:.0f} s)"
    )


if __name__ == "__main__":
    main()
