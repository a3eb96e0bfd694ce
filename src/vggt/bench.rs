//! The satellite-wise path's cost against the vanilla joint attention. K candidates are matched
//! against S UAV frames of T tokens either satellite-wise (each candidate's queries attend to the
//! UAV tokens only) or jointly (VGGT on all S + K frames: every token attends to every token).
//! Per global block and head that is ST·(S + K)T query·key pairs, linear in K, against
//! ((S + K)T)², quadratic; patch embedding, frame blocks and MLPs are linear in K on both paths.

use burn::tensor::{Device, Distribution, Tensor};

use crate::vggt::layers::attend;
use crate::vggt::{Vggt, VggtConfig, VggtError};

/// The part of the model a benchmark times.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// The global attention alone: `attend` on random q, k, v of the config's heads, once per
    /// global block (satellite-wise: the UAV's self-attention plus the candidates' queries).
    Attention,
    /// The aggregator: patch embedding, frame blocks and global blocks.
    Aggregator,
    /// The whole model: aggregator, camera head and DPT heads (satellite-wise on the K
    /// candidates, jointly on all S + K frames).
    Model,
}

/// One row: K and the best satellite-wise and joint times in milliseconds.
pub struct Timing {
    pub k: usize,
    pub satwise_ms: f64,
    pub joint_ms: f64,
}

/// Tokens of one `size`² frame: camera, registers and patches.
pub fn tokens_per_frame(cfg: &VggtConfig, size: usize) -> usize {
    cfg.patch_start_idx() + (size / cfg.patch_size).pow(2)
}

/// Query·key pairs of the global attention over all global blocks and heads, for `s` UAV
/// frames and `k` candidates of `t` tokens: (satellite-wise, joint).
pub fn global_pairs(cfg: &VggtConfig, s: usize, t: usize, k: usize) -> (u64, u64) {
    let per = (cfg.depth * cfg.num_heads) as u64;
    let (u, all) = ((s * t) as u64, ((s + k) * t) as u64);
    (per * u * all, per * all * all)
}

/// Least-squares fit of y ≈ a + b·x + c·x², as [a, b, c]; `None` unless there are at least
/// three distinct x.
pub fn fit_quadratic(xs: &[f64], ys: &[f64]) -> Option<[f64; 3]> {
    let mut distinct = xs.to_vec();
    distinct.sort_by(f64::total_cmp);
    distinct.dedup();
    if distinct.len() < 3 {
        return None;
    }
    // Normal equations M·p = r, M[i][j] = Σ x^(i+j), r[i] = Σ x^i·y.
    let mut m = nalgebra::Matrix3::<f64>::zeros();
    let mut r = nalgebra::Vector3::<f64>::zeros();
    for (&x, &y) in xs.iter().zip(ys) {
        let v = nalgebra::Vector3::new(1.0, x, x * x);
        m += v * v.transpose();
        r += v * y;
    }
    m.cholesky().map(|c| c.solve(&r).into())
}

fn random<const D: usize>(shape: [usize; D], device: &Device) -> Tensor<D> {
    Tensor::random(shape, Distribution::Uniform(0.0, 1.0), device)
}

/// Reads the sum of each tensor back, so that lazy backends finish their work.
fn sync<const D: usize>(ts: impl IntoIterator<Item = Tensor<D>>) -> Result<(), VggtError> {
    for t in ts {
        t.sum()
            .try_into_vec_as::<f32>()
            .map_err(|e| VggtError::TensorData {
                name: "benchmark output".into(),
                reason: format!("{e:?}"),
            })?;
    }
    Ok(())
}

/// Wall time of one run of `f`, in milliseconds.
fn time_ms(f: impl FnOnce() -> Result<(), VggtError>) -> Result<f64, VggtError> {
    let t = web_time::Instant::now();
    f()?;
    Ok(t.elapsed().as_secs_f64() * 1e3)
}

/// Random inputs of one K for both paths.
struct Inputs {
    uav: Tensor<4>,
    sat: Tensor<4>,
    /// `uav` and `sat` together.
    joint: Tensor<4>,
    /// Per-head q, k, v `[H, N·T, hd]` of the UAV tokens and of all S + K frames, and the
    /// candidates' queries.
    uav_qkv: [Tensor<3>; 3],
    joint_qkv: [Tensor<3>; 3],
    sat_q: Tensor<3>,
}

impl Inputs {
    fn random(cfg: &VggtConfig, s: usize, k: usize, size: usize, device: &Device) -> Self {
        let (heads, hd) = (cfg.num_heads, cfg.embed_dim / cfg.num_heads);
        let t = tokens_per_frame(cfg, size);
        let per_head = |n: usize| random([heads, n * t, hd], device);
        let (uav, sat) = (
            random([s, 3, size, size], device),
            random([k, 3, size, size], device),
        );
        Self {
            joint: Tensor::cat(vec![uav.clone(), sat.clone()], 0),
            uav,
            sat,
            uav_qkv: [0; 3].map(|_| per_head(s)),
            joint_qkv: [0; 3].map(|_| per_head(s + k)),
            sat_q: per_head(k),
        }
    }
}

/// One run of `stage` on the satellite-wise or the joint path.
fn run(model: &Vggt, stage: Stage, x: &Inputs, satwise: bool) -> Result<(), VggtError> {
    let (cfg, budget) = (model.config(), model.budget);
    let keep = cfg.used_layers();
    match (stage, satwise) {
        (Stage::Attention, true) => (0..cfg.depth).try_for_each(|_| {
            let [q, k, v] = x.uav_qkv.clone();
            let own = attend(q, k.clone(), v.clone(), budget);
            sync([own, attend(x.sat_q.clone(), k, v, budget)])
        }),
        (Stage::Attention, false) => (0..cfg.depth).try_for_each(|_| {
            let [q, k, v] = x.joint_qkv.clone();
            sync([attend(q, k, v, budget)])
        }),
        (Stage::Aggregator, true) => {
            let (u, c) =
                model
                    .aggregator
                    .forward(x.uav.clone(), Some(x.sat.clone()), &keep, budget);
            let c = c.and_then(|c| c.aggregated.last().cloned());
            sync(u.aggregated.last().cloned().into_iter().chain(c))
        }
        (Stage::Aggregator, false) => {
            let (o, _) = model
                .aggregator
                .forward(x.joint.clone(), None, &keep, budget);
            sync(o.aggregated.last().cloned())
        }
        (Stage::Model, true) => {
            let o = model.forward_satwise(x.uav.clone(), x.sat.clone())?;
            sync([o.sat_depth])?;
            sync([o.sat_pose_enc])
        }
        (Stage::Model, false) => {
            let o = model.forward(x.joint.clone())?;
            sync([o.depth])?;
            sync(o.pose_enc_iters.last().cloned())
        }
    }
}

/// Times `stage` on both paths for each K in `ks`, with `s` UAV frames of `size`² pixels (a
/// multiple of the patch size) and random inputs. After one untimed warm-up of each path, each
/// of `reps` rounds times every K, both paths in turn, so that a change in the machine's load
/// hits every K and both paths alike; each time is the best of the rounds.
pub fn satwise_scaling(
    model: &Vggt,
    stage: Stage,
    s: usize,
    size: usize,
    ks: &[usize],
    reps: usize,
    device: &Device,
) -> Result<Vec<Timing>, VggtError> {
    let inputs: Vec<Inputs> = ks
        .iter()
        .map(|&k| Inputs::random(model.config(), s, k, size, device))
        .collect();
    if let Some(x) = inputs.first() {
        run(model, stage, x, true)?;
        run(model, stage, x, false)?;
    }
    let mut best = vec![[f64::INFINITY; 2]; ks.len()];
    for _ in 0..reps.max(1) {
        for (b, x) in best.iter_mut().zip(&inputs) {
            b[0] = b[0].min(time_ms(|| run(model, stage, x, true))?);
            b[1] = b[1].min(time_ms(|| run(model, stage, x, false))?);
        }
    }
    Ok(ks
        .iter()
        .zip(best)
        .map(|(&k, [satwise_ms, joint_ms])| Timing {
            k,
            satwise_ms,
            joint_ms,
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fit_recovers_a_quadratic() {
        let xs = [1.0, 2.0, 4.0, 8.0, 16.0];
        let ys = xs.map(|x| 3.0 + 2.0 * x + 0.5 * x * x);
        let [a, b, c] = fit_quadratic(&xs, &ys).unwrap();
        assert!((a - 3.0).abs() < 1e-9 && (b - 2.0).abs() < 1e-9 && (c - 0.5).abs() < 1e-9);
        assert!(fit_quadratic(&[1.0, 1.0, 2.0], &[1.0, 1.0, 2.0]).is_none());
    }

    #[test]
    fn pairs_are_linear_and_quadratic_in_k() {
        let cfg = VggtConfig::vggt_1b();
        let ks = [1.0, 2.0, 4.0, 8.0, 16.0];
        let pairs = ks.map(|k| global_pairs(&cfg, 3, 10, k as usize));
        let [_, _, c] = fit_quadratic(&ks, &pairs.map(|p| p.0 as f64)).unwrap();
        assert!(c.abs() < 1e-6);
        let [_, _, c] = fit_quadratic(&ks, &pairs.map(|p| p.1 as f64)).unwrap();
        assert!((c - (cfg.depth * cfg.num_heads * 100) as f64).abs() < 1e-3);
    }
}
