#!/usr/bin/env python3
"""Times the official PyTorch VGGT (facebookresearch/vggt) on the CPU, for comparison with
`uavloc vggt`.

The model is built from a config in the vggt-tiny fixture's config.json schema (any sizes), out of
the official modules: `Aggregator` (with a `DinoVisionTransformer` with registers as its patch
embed), `CameraHead` and two `DPTHead`s, held by the official `VGGT` module so that its own
`forward` runs. Weights: the fixture's (or any) safetensors state dict with the official key names,
or random ones (`--seed`), which `--save-weights` writes so that `uavloc vggt` can load the same.

Input: `images` [S,3,H,W] in [0,1] from a safetensors file, the format `uavloc vggt --images`
reads (`--random-images S H W` writes one first). Timing: `torch.no_grad()`, one warm-up forward,
then the best of `--repeat` forwards (each including the pose-encoding-to-camera conversion, as
`uavloc vggt` does), on `--threads` intra-op threads. Prints (and with `--json` writes) a JSON
object with the times; `--out` writes the outputs under `uavloc vggt`'s names and shapes, and
`--compare` reports the largest absolute difference to another such file.

The official code is not part of uavloc: pass the folder that holds its `vggt` package with
`--vggt-src` (or set VGGT_SRC). Needs torch, numpy, safetensors and huggingface_hub.

    python3 scripts/bench_torch_vggt.py --vggt-src DIR --config CONFIG.json
        [--weights W.safetensors | --seed N [--save-weights W.safetensors]]
        --images IN.safetensors [--random-images S H W] [--threads 2] [--repeat 3]
        [--out OUT.safetensors] [--compare UAVLOC_OUT.safetensors] [--json REPORT.json]
"""

import argparse
import functools
import json
import os
import platform
import sys
import time


def parse_args():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--vggt-src", default=os.environ.get("VGGT_SRC"),
                   help="folder holding the official `vggt` package (default: $VGGT_SRC)")
    p.add_argument("--config", required=True, help="config.json in the vggt-tiny fixture's schema")
    p.add_argument("--weights", help="state dict (safetensors, official key names); default: random")
    p.add_argument("--seed", type=int, default=0, help="seed of the random weights and images")
    p.add_argument("--save-weights", help="write the model's state dict here (safetensors)")
    p.add_argument("--images", required=True, help="safetensors with `images` [S,3,H,W] in [0,1]")
    p.add_argument("--random-images", type=int, nargs=3, metavar=("S", "H", "W"),
                   help="first write S uniform random frames of H×W to --images")
    p.add_argument("--threads", type=int, default=2, help="torch.set_num_threads (default 2)")
    p.add_argument("--repeat", type=int, default=3, help="timed forwards after the warm-up")
    p.add_argument("--out", help="write the outputs here (safetensors, uavloc vggt's names)")
    p.add_argument("--compare", help="a uavloc vggt --out file to compare the outputs with")
    p.add_argument("--json", help="also write the report here")
    p.add_argument("--no-run", action="store_true",
                   help="only build (and --save-weights / --random-images), no forward")
    return p.parse_args()


def build(cfg, torch):
    """The official VGGT modules at the config's sizes (random weights, the official init)."""
    from vggt.heads.camera_head import CameraHead
    from vggt.heads.dpt_head import DPTHead
    from vggt.layers.attention import MemEffAttention
    from vggt.layers.block import Block
    from vggt.layers.vision_transformer import DinoVisionTransformer
    from vggt.models.aggregator import Aggregator
    from vggt.models.vggt import VGGT

    pe = cfg["patch_embed"]
    if pe["kind"] != "dinov2_reg":
        sys.exit(f"patch_embed.kind {pe['kind']!r}: only dinov2_reg is supported")
    # DinoVisionTransformer hard-codes LayerNorm(eps=1e-6), as the official vit_* builders do.
    if abs(pe.get("layer_norm_eps", 1e-6) - 1e-6) > 1e-12:
        sys.exit("patch_embed.layer_norm_eps must be 1e-6 (the official DINOv2)")

    # The official VGGT module holds the parts and runs its own forward. Its constructor makes a
    # full-size aggregator (VGGT-1B's), so it is skipped: the module is given the parts at the
    # config's sizes under the same names (the track head stays off, as without query points).
    model = VGGT.__new__(VGGT)
    torch.nn.Module.__init__(model)
    model.track_head = None

    agg = Aggregator(
        img_size=cfg["img_size"], patch_size=cfg["patch_size"], embed_dim=cfg["embed_dim"],
        depth=cfg["depth"], num_heads=cfg["num_heads"], mlp_ratio=cfg["mlp_ratio"],
        num_register_tokens=cfg["num_register_tokens"], patch_embed="conv",
        aa_order=list(cfg["aa_order"]), aa_block_size=cfg["aa_block_size"],
        qk_norm=cfg["qk_norm"], rope_freq=cfg["rope_freq"],
    )
    # What Aggregator.__build_patch_embed__ does for "dinov2_vit*14_reg", at the config's sizes
    # (the official vit_small/base/large/giant2 differ only in these numbers).
    agg.patch_embed = DinoVisionTransformer(
        img_size=cfg["img_size"], patch_size=cfg["patch_size"], embed_dim=pe["embed_dim"],
        depth=pe["depth"], num_heads=pe["num_heads"], mlp_ratio=pe["mlp_ratio"],
        block_fn=functools.partial(Block, attn_class=MemEffAttention),
        num_register_tokens=pe["num_register_tokens"],
        interpolate_antialias=pe["interpolate_antialias"],
        interpolate_offset=pe["interpolate_offset"], block_chunks=0, init_values=1.0,
    )
    agg.patch_embed.mask_token.requires_grad_(False)
    model.aggregator = agg

    ch = cfg["camera_head"]
    cam = CameraHead(
        dim_in=ch["dim_in"], trunk_depth=ch["trunk_depth"],
        pose_encoding_type=ch["pose_encoding"], num_heads=ch["num_heads"],
        mlp_ratio=ch["mlp_ratio"], trans_act=ch["trans_act"], quat_act=ch["quat_act"],
        fl_act=ch["fl_act"],
    )
    if ch["num_iterations"] != 4:  # VGGT.forward calls the head with its default, 4
        cam.forward = functools.partial(cam.forward, num_iterations=ch["num_iterations"])
    model.camera_head = cam

    def dpt(h):
        return DPTHead(
            dim_in=h["dim_in"], patch_size=cfg["patch_size"], output_dim=h["output_dim"],
            activation=h["activation"], conf_activation=h["conf_activation"],
            features=h["features"], out_channels=list(h["out_channels"]),
            intermediate_layer_idx=list(h["intermediate_layer_idx"]), pos_embed=h["pos_embed"],
        )

    model.depth_head = dpt(cfg["depth_head"])
    model.point_head = dpt(cfg["point_head"])
    return model.eval()


def forward(model, images, torch):
    """One forward as `uavloc vggt` runs it: the model, then cameras from the pose encoding."""
    from vggt.utils.pose_enc import pose_encoding_to_extri_intri

    pred = model(images)
    extrinsic, intrinsic = pose_encoding_to_extri_intri(pred["pose_enc"], images.shape[-2:])
    s, _, h, w = images.shape
    return {
        "pose_enc": pred["pose_enc"].reshape(s, 9),
        "depth": pred["depth"].reshape(s, h, w),
        "depth_conf": pred["depth_conf"].reshape(s, h, w),
        "world_points": pred["world_points"].reshape(s, h, w, 3),
        "world_points_conf": pred["world_points_conf"].reshape(s, h, w),
        "extrinsic": extrinsic.reshape(s, 3, 4),
        "intrinsic": intrinsic.reshape(s, 3, 3),
    }


def main():
    args = parse_args()
    if not args.vggt_src:
        sys.exit("--vggt-src (or VGGT_SRC): the folder holding the official `vggt` package")
    sys.path.insert(0, os.path.abspath(args.vggt_src))

    import numpy as np
    import torch
    from safetensors.numpy import load_file, save_file

    torch.set_num_threads(args.threads)
    with open(args.config) as f:
        cfg = json.load(f)

    torch.manual_seed(args.seed)
    t = time.perf_counter()
    model = build(cfg, torch)
    if args.weights:
        state = {k: torch.from_numpy(v) for k, v in load_file(args.weights).items()}
        missing, unexpected = model.load_state_dict(state, strict=False)
        if missing or unexpected:
            sys.exit(f"{args.weights}: missing {missing}, unexpected {unexpected}")
    build_s = time.perf_counter() - t
    params = sum(p.numel() for p in model.parameters())
    if args.save_weights:
        save_file({k: v.detach().contiguous().numpy() for k, v in model.state_dict().items()},
                  args.save_weights)

    if args.random_images:
        s, h, w = args.random_images
        g = torch.Generator().manual_seed(args.seed)
        imgs = torch.rand(s, 3, h, w, generator=g)
        save_file({"images": imgs.numpy()}, args.images)
    images = torch.from_numpy(load_file(args.images)["images"]).float()
    if images.dim() != 4 or images.shape[1] != 3:
        sys.exit(f"{args.images}: images {list(images.shape)}, expected [S, 3, H, W]")

    report = {
        "torch": torch.__version__, "threads": torch.get_num_threads(),
        "cpu": platform.processor() or platform.machine(), "config": args.config,
        "weights": args.weights or f"random (seed {args.seed})", "parameters": params,
        "images": list(images.shape), "build_s": build_s,
    }
    if args.no_run:
        print(json.dumps(report, indent=1))
        return

    times = []
    with torch.no_grad():
        t = time.perf_counter()
        out = forward(model, images, torch)
        report["first_s"] = time.perf_counter() - t
        for _ in range(args.repeat):
            t = time.perf_counter()
            out = forward(model, images, torch)
            times.append(time.perf_counter() - t)
    report["times_s"] = times
    report["best_s"] = min(times) if times else report["first_s"]
    out = {k: v.contiguous().numpy().astype(np.float32) for k, v in out.items()}
    if args.out:
        save_file(out, args.out)
    if args.compare:
        other = load_file(args.compare)

        def max_abs_diff(a, b):
            same = (a == b) | (np.isnan(a) & np.isnan(b))  # equal infinities count as equal
            return float(np.where(same, 0.0, np.abs(a - b)).max())

        report["max_abs_diff"] = {
            k: max_abs_diff(v, other[k].reshape(v.shape))
            for k, v in out.items() if k in other and other[k].size == v.size
        }
    text = json.dumps(report, indent=1)
    print(text)
    if args.json:
        with open(args.json, "w") as f:
            f.write(text + "\n")


if __name__ == "__main__":
    main()
