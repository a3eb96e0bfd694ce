#!/usr/bin/env python3
"""OpenCV baseline for uavloc's classical reconstruction engine.

Runs a plain incremental structure-from-motion pipeline built from stock OpenCV calls on the
frames of synthetic scenes made by `uavloc synth`, and scores the camera poses against the true
cameras in synth.json after a Sim(3) alignment. There is NO bundle adjustment: the pip OpenCV
package has none, so poses come from PnP alone and points from two-view triangulation.

    pip install opencv-python-headless numpy
    python3 scripts/bench_opencv.py SCENE_DIR [SCENE_DIR ...] [--json OUT.json] [--no-fov]
                                    [--threads N]
"""
import argparse
import json
import math
import os
import sys
import time

import cv2
import numpy as np

# Pipeline settings (the brief's values).
N_FEATURES = 2000       # ORB keypoints per frame
RATIO = 0.8             # Lowe ratio test
WINDOW = 3              # match each frame with its next WINDOW frames
E_THRESH = 1.5          # essential-matrix RANSAC threshold, px
E_PROB = 0.999
PNP_THRESH = 4.0        # solvePnPRansac reprojection threshold, px
TRI_THRESH = 4.0        # max reprojection error of a triangulated point, px
MIN_ANGLE_DEG = 1.5     # min triangulation angle of a point
INIT_MIN_ANGLE_DEG = 2.0  # "enough parallax": median triangulation angle of the initial pair
MIN_PNP = 12            # min 2D-3D correspondences (and PnP inliers) to register a frame
DEFAULT_HFOV = 60.0     # assumed HFOV with --no-fov


def intrinsics(w, h, hfov_deg):
    """Pinhole K: f = w/2/tan(hfov/2), principal point at the image centre."""
    f = w / 2.0 / math.tan(math.radians(hfov_deg) / 2.0)
    return np.array([[f, 0, w / 2.0], [0, f, h / 2.0], [0, 0, 1]], dtype=np.float64)


def load_scene(scene_dir, no_fov):
    """Decoded grayscale frames, K, and the true (R, centre) of each frame."""
    with open(os.path.join(scene_dir, "scene.json")) as f:
        scene = json.load(f)
    with open(os.path.join(scene_dir, "synth.json")) as f:
        synth = json.load(f)
    images = []
    for fr in scene["frames"]:
        img = cv2.imread(os.path.join(scene_dir, fr["image"]), cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise RuntimeError("cannot read " + fr["image"])
        images.append(img)
    hfov = DEFAULT_HFOV if no_fov else float(scene.get("camera", {}).get("hfov_deg", DEFAULT_HFOV))
    h, w = images[0].shape
    # World-to-camera rotation has rows right, down, forward (x east, y north, z up).
    truth = [(np.array([c["right"], c["down"], c["forward"]], dtype=np.float64),
              np.array(c["center"], dtype=np.float64)) for c in synth["cameras"]]
    if len(truth) != len(images):
        raise RuntimeError("synth.json has %d cameras for %d frames" % (len(truth), len(images)))
    name = scene.get("name", os.path.basename(scene_dir.rstrip("/")))
    return name, images, intrinsics(w, h, hfov), hfov, truth


# ---------------------------------------------------------------------------------------------
# Matching


def mutual_ratio_matches(matcher, da, db):
    """Index pairs (ia, ib) passing the ratio test in both directions and mutually best."""
    def one_way(q, t):
        best = {}
        for m in matcher.knnMatch(q, t, k=2):
            if len(m) == 2 and m[0].distance < RATIO * m[1].distance:
                best[m[0].queryIdx] = m[0].trainIdx
        return best
    ab, ba = one_way(da, db), one_way(db, da)
    return [(a, b) for a, b in ab.items() if ba.get(b) == a]


def verified_pairs(kps, descs, K):
    """Geometrically verified matches {(i, j): (idx_i, idx_j, E)} for j in i+1..i+WINDOW."""
    matcher = cv2.BFMatcher(cv2.NORM_HAMMING)
    pts = [np.float64([k.pt for k in kp]) for kp in kps]
    pairs = {}
    n = len(kps)
    for i in range(n):
        for j in range(i + 1, min(n, i + 1 + WINDOW)):
            if descs[i] is None or descs[j] is None:
                continue
            m = mutual_ratio_matches(matcher, descs[i], descs[j])
            if len(m) < 8:
                continue
            ia = np.array([a for a, _ in m])
            ib = np.array([b for _, b in m])
            try:
                E, mask = cv2.findEssentialMat(pts[i][ia], pts[j][ib], K, method=cv2.RANSAC,
                                               prob=E_PROB, threshold=E_THRESH)
            except cv2.error:  # degenerate input (e.g. no motion): not a verified pair
                continue
            if E is None or mask is None:
                continue
            if E.shape[0] > 3:  # several solutions: keep the first
                E = E[:3]
            keep = mask.ravel().astype(bool)
            if keep.sum() >= 8:
                pairs[(i, j)] = (ia[keep], ib[keep], E)
    return pts, pairs


def build_tracks(pairs):
    """Union-find over (frame, keypoint) nodes; tracks seen twice in one frame are dropped.
    Returns a list of {frame: keypoint index} dicts."""
    parent = {}

    def find(x):
        parent.setdefault(x, x)
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for (i, j), (ia, ib, _) in pairs.items():
        for a, b in zip(ia.tolist(), ib.tolist()):
            ra, rb = find((i, a)), find((j, b))
            if ra != rb:
                parent[ra] = rb
    groups = {}
    for node in list(parent):
        groups.setdefault(find(node), []).append(node)
    tracks = []
    for nodes in groups.values():
        frames = [f for f, _ in nodes]
        if len(nodes) >= 2 and len(set(frames)) == len(frames):
            tracks.append(dict(nodes))
    return tracks


# ---------------------------------------------------------------------------------------------
# Registration


def projection(K, R, t):
    return K @ np.hstack([R, t.reshape(3, 1)])


def reproj_err(K, R, t, X, uv):
    """Pixel reprojection errors of points X (N×3) observed at uv (N×2), and their depths."""
    Xc = X @ R.T + t
    p = Xc @ K.T
    with np.errstate(divide="ignore", invalid="ignore"):
        e = np.linalg.norm(p[:, :2] / p[:, 2:3] - uv, axis=1)
    return np.nan_to_num(e, nan=np.inf), Xc[:, 2]


def triangulate_track(K, poses, pts, track):
    """Triangulate one track from its first and last registered views (furthest apart in the
    sequence: a cheap proxy for the widest angle); reject it on a small angle, negative depth or
    a reprojection error over TRI_THRESH in any registered view. Returns a 3-vector or None."""
    views = [f for f in track if f in poses]
    if len(views) < 2:
        return None
    centres = {f: -poses[f][0].T @ poses[f][1] for f in views}
    a, b = min(views), max(views)
    Ra, ta = poses[a]
    Rb, tb = poses[b]
    Xh = cv2.triangulatePoints(projection(K, Ra, ta), projection(K, Rb, tb),
                               pts[a][track[a]].reshape(2, 1), pts[b][track[b]].reshape(2, 1))
    if abs(Xh[3, 0]) < 1e-12:
        return None
    X = Xh[:3, 0] / Xh[3, 0]
    ra, rb = X - centres[a], X - centres[b]
    cosang = ra @ rb / (np.linalg.norm(ra) * np.linalg.norm(rb) + 1e-12)
    if math.degrees(math.acos(max(-1.0, min(1.0, cosang)))) < MIN_ANGLE_DEG:
        return None
    for f in views:
        e, z = reproj_err(K, poses[f][0], poses[f][1], X[None], pts[f][track[f]][None])
        if z[0] <= 0 or e[0] > TRI_THRESH:
            return None
    return X


def initial_pair(K, pts, pairs, n):
    """Consecutive pair with the most inliers whose two-view reconstruction has enough parallax.
    Returns (i, j, R, t) with camera i at the origin, or None."""
    cands = sorted(((len(pairs[(i, i + 1)][0]), i) for i in range(n - 1) if (i, i + 1) in pairs),
                   reverse=True)
    for _, i in cands:
        ia, ib, E = pairs[(i, i + 1)]
        p1, p2 = pts[i][ia], pts[i + 1][ib]
        try:
            good, R, t, mask = cv2.recoverPose(E, p1, p2, K)
        except cv2.error:
            continue
        if good < 30:
            continue
        sel = mask.ravel() > 0
        Xh = cv2.triangulatePoints(projection(K, np.eye(3), np.zeros(3)),
                                   projection(K, R, t.ravel()), p1[sel].T, p2[sel].T)
        X = (Xh[:3] / Xh[3]).T
        c2 = -R.T @ t.ravel()
        r1, r2 = X, X - c2
        norms = np.linalg.norm(r1, axis=1) * np.linalg.norm(r2, axis=1)
        cosang = np.sum(r1 * r2, 1) / (norms + 1e-12)
        ang = np.degrees(np.arccos(np.clip(cosang, -1, 1)))
        if np.median(ang) >= INIT_MIN_ANGLE_DEG:
            return i, i + 1, R, t.ravel()
    return None


def register(K, pts, pairs, tracks, n):
    """Incremental registration. Returns (poses {frame: (R, t)}, points {track id: X})."""
    init = initial_pair(K, pts, pairs, n)
    if init is None:
        return {}, {}
    i, j, R, t = init
    poses = {i: (np.eye(3), np.zeros(3)), j: (R, t)}
    points = {}

    def triangulate_new():
        for k, tr in enumerate(tracks):
            if k not in points:
                X = triangulate_track(K, poses, pts, tr)
                if X is not None:
                    points[k] = X

    triangulate_new()
    failed = set()
    while True:
        # Next frame: the unregistered one seeing the most triangulated tracks.
        corr = {}
        for k, X in points.items():
            for f, kp in tracks[k].items():
                if f not in poses and f not in failed:
                    corr.setdefault(f, []).append((X, pts[f][kp]))
        corr = {f: c for f, c in corr.items() if len(c) >= MIN_PNP}
        if not corr:
            break
        f = max(corr, key=lambda q: len(corr[q]))
        obj = np.float64([c[0] for c in corr[f]])
        img = np.float64([c[1] for c in corr[f]])
        try:
            ok, rvec, tvec, inl = cv2.solvePnPRansac(obj, img, K, None,
                                                     reprojectionError=PNP_THRESH,
                                                     iterationsCount=1000, confidence=0.999)
        except cv2.error:
            ok = False
        if not ok or inl is None or len(inl) < MIN_PNP:
            failed.add(f)
            continue
        poses[f] = (cv2.Rodrigues(rvec)[0], tvec.ravel())
        failed.clear()  # new points may now let earlier failures succeed
        triangulate_new()
    return poses, points


# ---------------------------------------------------------------------------------------------
# Scoring


def umeyama(src, dst):
    """Similarity (s, R, t) minimising |dst - (s R src + t)|^2 (Umeyama 1991)."""
    ms, md = src.mean(0), dst.mean(0)
    a, b = src - ms, dst - md
    U, S, Vt = np.linalg.svd(b.T @ a / len(src))
    D = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        D[2, 2] = -1
    R = U @ D @ Vt
    var = (a ** 2).sum() / len(src)
    s = np.trace(np.diag(S) @ D) / var if var > 0 else 1.0
    return s, R, md - s * R @ ms


def score(poses, truth):
    """Rotation errors (deg) and centre errors (share of the true trajectory's extent)."""
    true_c = np.array([c for _, c in truth])
    extent = float(np.linalg.norm(true_c.max(0) - true_c.min(0)))
    frames = sorted(poses)
    if len(frames) < 3:
        return None
    est_c = np.array([-poses[f][0].T @ poses[f][1] for f in frames])
    s, Rs, ts = umeyama(est_c, true_c[frames])
    rot, pos = [], []
    for f, c in zip(frames, est_c):
        # World-to-camera rotation expressed in the true frame: R_est · Rs^T.
        dR = truth[f][0] @ (poses[f][0] @ Rs.T).T
        rot.append(math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(dR) - 1) / 2)))))
        pos.append(float(np.linalg.norm(s * Rs @ c + ts - truth[f][1])) / extent)
    # Alignment-free check: error of the relative rotation R_a R_b^T over all registered pairs.
    # Centre-only Sim(3) leaves the roll about a near-straight flyover path poorly determined.
    rel = []
    for x in range(len(frames)):
        for y in range(x + 1, len(frames)):
            a, b = frames[x], frames[y]
            dR = (truth[a][0] @ truth[b][0].T).T @ (poses[a][0] @ poses[b][0].T)
            rel.append(math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(dR) - 1) / 2)))))
    return dict(rot_med_deg=float(np.median(rot)), rot_max_deg=float(np.max(rot)),
                pos_med_rel=float(np.median(pos)), pos_max_rel=float(np.max(pos)),
                relrot_med_deg=float(np.median(rel)), extent_m=extent)


def run_scene(scene_dir, no_fov):
    name, images, K, hfov, truth = load_scene(scene_dir, no_fov)  # decoding is not timed
    n = len(images)
    t0 = time.perf_counter()
    orb = cv2.ORB_create(N_FEATURES)
    kps, descs = zip(*[orb.detectAndCompute(im, None) for im in images])
    t1 = time.perf_counter()
    pts, pairs = verified_pairs(kps, descs, K)
    tracks = build_tracks(pairs)
    t2 = time.perf_counter()
    poses, points = register(K, pts, pairs, tracks, n)
    t3 = time.perf_counter()
    res = dict(scene=scene_dir, name=name, frames=n, registered=len(poses), hfov_deg=hfov,
               keypoints_mean=float(np.mean([len(k) for k in kps])), verified_pairs=len(pairs),
               tracks=len(tracks), points=len(points),
               t_features_s=t1 - t0, t_matching_s=t2 - t1, t_registration_s=t3 - t2,
               t_total_s=t3 - t0)
    acc = score(poses, truth)
    res.update(acc if acc else dict(rot_med_deg=None, rot_max_deg=None, pos_med_rel=None,
                                    pos_max_rel=None, relrot_med_deg=None,
                                    extent_m=None))
    res["status"] = "ok" if len(poses) == n else ("partial" if acc else "failed")
    return res


def fmt(v, spec):
    return "   -  " if v is None else format(v, spec)


def figures(r):
    """The accuracy and timing part of an output line (a scene's figures or their medians)."""
    return ("reg %4.1f/%-2d pts %5.0f  rot med %s max %s deg  pos med %s max %s  relrot %s deg  "
            "t feat %.2f match %.2f reg %.2f total %.2f s" % (
                r["registered"], r["frames"], r["points"],
                fmt(r["rot_med_deg"], "6.3f"), fmt(r["rot_max_deg"], "7.3f"),
                fmt(r["pos_med_rel"], "6.4f"), fmt(r["pos_max_rel"], "6.4f"),
                fmt(r["relrot_med_deg"], "6.3f"), r["t_features_s"], r["t_matching_s"],
                r["t_registration_s"], r["t_total_s"]))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenes", nargs="+", metavar="SCENE_DIR")
    ap.add_argument("--json", metavar="OUT.json", help="write the per-scene figures here")
    ap.add_argument("--no-fov", action="store_true", help="ignore hfov_deg; assume 60 degrees")
    ap.add_argument("--threads", type=int, help="cv2.setNumThreads (default: OpenCV's own)")
    args = ap.parse_args()
    if args.threads is not None:
        cv2.setNumThreads(args.threads)
    threads = cv2.getNumThreads()
    print("OpenCV %s, %d threads; ORB %d, ratio %.2f + mutual, window %d; NO bundle adjustment "
          "(none in pip OpenCV)%s" % (cv2.__version__, threads, N_FEATURES, RATIO, WINDOW,
                                      "; K from assumed 60 deg HFOV" if args.no_fov else ""))
    print("rot/pos: after a Sim(3) fit of the centres; pos = centre error / bounding-box diagonal "
          "of the true centres;\nrelrot: median alignment-free error of relative rotations")
    results = []
    for d in args.scenes:
        try:
            r = run_scene(d, args.no_fov)
        except Exception as e:  # a broken scene is reported, not fatal
            r = dict(scene=d, name=os.path.basename(d.rstrip("/")), status="error",
                     error=str(e).strip())
            print("%-22s ERROR %s" % (r["name"][:22], r["error"]))
        else:
            print("%-22s %s  %s" % (r["name"][:22], figures(r), r["status"]))
        results.append(r)
        sys.stdout.flush()

    def med(key):
        v = [r[key] for r in results if r.get(key) is not None]
        return float(np.median(v)) if v else None
    keys = ["registered", "frames", "points", "rot_med_deg", "rot_max_deg", "pos_med_rel",
            "pos_max_rel", "relrot_med_deg", "t_features_s", "t_matching_s", "t_registration_s",
            "t_total_s"]
    summary = {k: med(k) for k in keys}
    summary["scenes"] = len(results)
    summary["fully_registered"] = sum(r.get("status") == "ok" for r in results)
    if summary["frames"] is not None:
        print("%-22s %s  (medians; %d/%d scenes fully registered)" % (
            "SUMMARY", figures(summary), summary["fully_registered"], len(results)))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(dict(opencv=cv2.__version__, threads=threads, bundle_adjustment=False,
                           no_fov=args.no_fov, scenes=results, summary=summary), f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
