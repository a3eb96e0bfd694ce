//! Memory discipline of the VGGT port, measured: a mid-size config (DINOv2 and aggregator at
//! embed 384, depth 12; heads at 768 in) with random weights on 12 frames of 518×294, on the CPU
//! backend, with every heap allocation counted. The peak above the weights must stay inside a
//! budget computed from the config (stated below), which leaves no room for a full global
//! attention score matrix (6 heads × 9 384² tokens × 4 B = 2.1 GB).

use burn::tensor::{Device, Distribution, Tensor};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering::Relaxed};
use uavloc::vggt::{DEFAULT_ATTENTION_BUDGET, Vggt, VggtConfig};

/// The system allocator, counting the bytes live now and at the peak.
struct Counting;

static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

fn grew(n: usize) {
    let now = LIVE.fetch_add(n, Relaxed) + n;
    PEAK.fetch_max(now, Relaxed);
}

// SAFETY: every call goes to `System` with the caller's layout; the counters only observe it.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(l) };
        if !p.is_null() {
            grew(l.size());
        }
        p
    }
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        let p = unsafe { System.alloc_zeroed(l) };
        if !p.is_null() {
            grew(l.size());
        }
        p
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) };
        LIVE.fetch_sub(l.size(), Relaxed);
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, new: usize) -> *mut u8 {
        let q = unsafe { System.realloc(p, l, new) };
        if !q.is_null() {
            LIVE.fetch_sub(l.size(), Relaxed);
            grew(new);
        }
        q
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

const MIB: f64 = (1 << 20) as f64;

/// The vggt-tiny schema at mid size.
fn mid_config() -> VggtConfig {
    let dpt = |output_dim: usize, activation: &str| {
        serde_json::json!({
            "dim_in": 768, "output_dim": output_dim, "activation": activation,
            "conf_activation": "expp1", "features": 64, "out_channels": [48, 96, 192, 384],
            "intermediate_layer_idx": [2, 5, 8, 11], "pos_embed": true,
        })
    };
    let cfg = serde_json::json!({
        "img_size": 518, "patch_size": 14, "embed_dim": 384, "depth": 12, "num_heads": 6,
        "mlp_ratio": 4.0, "num_register_tokens": 4, "qk_norm": true, "rope_freq": 100,
        "aa_order": ["frame", "global"], "aa_block_size": 1,
        "patch_embed": {
            "kind": "dinov2_reg", "embed_dim": 384, "depth": 12, "num_heads": 6,
            "mlp_ratio": 4.0, "num_register_tokens": 4, "interpolate_antialias": true,
            "interpolate_offset": 0.0, "layer_norm_eps": 1e-6,
        },
        "camera_head": {
            "dim_in": 768, "trunk_depth": 2, "num_heads": 12, "mlp_ratio": 4,
            "num_iterations": 4, "pose_encoding": "absT_quaR_FoV", "trans_act": "linear",
            "quat_act": "linear", "fl_act": "relu",
        },
        "depth_head": dpt(2, "exp"),
        "point_head": dpt(4, "inv_log"),
    });
    VggtConfig::from_json(&cfg.to_string()).expect("mid-size config")
}

#[test]
fn mid_size_forward_stays_inside_its_memory_budget() {
    let (s, h, w) = (12usize, 294usize, 518usize);
    let cfg = mid_config();
    let device = Device::flex();
    let before = LIVE.load(Relaxed);
    let model = Vggt::random(&cfg, 1, &device).expect("random mid-size model");
    let weights = LIVE.load(Relaxed) - before;
    let images = Tensor::<4>::random([s, 3, h, w], Distribution::Uniform(0.0, 1.0), &device);
    let base = LIVE.load(Relaxed);
    PEAK.store(base, Relaxed);
    let t = std::time::Instant::now();
    let out = model.forward(images).expect("forward");
    let depth = out.depth.into_data();
    let seconds = t.elapsed().as_secs_f64();
    let peak = PEAK.load(Relaxed) - base;
    assert_eq!(depth.shape().as_slice(), &[s, h, w, 1]);

    // The budget, from the config: f32 everywhere, T = S·P tokens of C channels.
    let c = cfg.embed_dim;
    let p = (h / 14) * (w / 14) + 1 + cfg.num_register_tokens;
    let tokens = (s * p * c * 4) as f64;
    let kept = cfg.used_layers().len() as f64 * 2.0 * tokens; // frame ‖ global outputs
    let block = 16.0 * tokens; // x, norm, q, k, v, attention out, the 4C MLP hidden ×2, sums
    let attention = 3.0 * DEFAULT_ATTENTION_BUDGET as f64; // scores, exp, softmax of one chunk
    let dpt_frame = 16.0 * (cfg.depth_head.features * h * w * 4) as f64; // one frame's maps
    let outputs = (s * h * w * 4 * (1 + 1 + 3 + 1) + s * 3 * h * w * 4) as f64;
    let budget = kept + block + attention + dpt_frame + outputs;
    let full_scores = (cfg.num_heads * (s * p) * (s * p) * 4) as f64;
    println!(
        "mid-size VGGT, {s} frames of {w}×{h} ({} tokens), {seconds:.1} s: weights {:.0} MiB; \
         peak above weights and input {:.0} MiB; budget {:.0} MiB (kept layers {:.0}, block \
         {:.0}, attention {:.0}, DPT frame {:.0}, outputs {:.0}); a full global score matrix \
         would be {:.0} MiB",
        s * p,
        weights as f64 / MIB,
        peak as f64 / MIB,
        budget / MIB,
        kept / MIB,
        block / MIB,
        attention / MIB,
        dpt_frame / MIB,
        outputs / MIB,
        full_scores / MIB
    );
    assert!(
        (peak as f64) <= budget,
        "peak {:.0} MiB over the budget {:.0} MiB",
        peak as f64 / MIB,
        budget / MIB
    );
    assert!(
        budget < full_scores,
        "the budget must not hold a full score matrix"
    );
}
