use super::super::testdata::{PseudoBev, STRIDE, load, pseudo_bev, tile};
use super::*;

const SCENES: [&str; 3] = ["0001", "0008", "0017"];

/// Angle, relative scale and tile-centre position errors (degrees, fraction, tile px).
fn errors(a: &Alignment, truth: &PseudoBev, side: f64) -> (f64, f64, f64) {
    let dth = (a.theta - truth.theta + PI).rem_euclid(2.0 * PI) - PI;
    let ds = a.scale / truth.scale - 1.0;
    let true_sim = Sim {
        theta: truth.theta,
        scale: truth.scale,
        t: truth.t,
    };
    let est = Sim {
        theta: a.theta,
        scale: a.scale,
        t: a.t,
    };
    // The BEV point under the tile centre, by the true transform, mapped by the estimate.
    let c = [side / 2.0, side / 2.0];
    let (sn, cs) = truth.theta.sin_cos();
    let d = [
        (c[0] - truth.t[0]) / truth.scale,
        (c[1] - truth.t[1]) / truth.scale,
    ];
    let xb = [cs * d[0] + sn * d[1], -sn * d[0] + cs * d[1]];
    let back = true_sim.apply(xb);
    assert!((back[0] - c[0]).abs() < 1e-6 && (back[1] - c[1]).abs() < 1e-6);
    let p = est.apply(xb);
    (
        dth.to_degrees().abs(),
        ds.abs(),
        ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2)).sqrt(),
    )
}

/// Aligns `count` pseudo-BEVs per shipped scene to their true tile and to a wrong tile
/// (another scene's); returns (successes, total, true peak above wrong peak, seconds each).
fn run(cover: f64, jitter: f64, count: usize, seed0: u64) -> (usize, usize, usize, f64) {
    let (mut ok, mut total, mut separated, mut time) = (0, 0, 0, 0.0);
    let mosaics: Vec<_> = SCENES
        .iter()
        .map(|s| load(&format!("{s}-mosaic.jpg")))
        .collect();
    for (si, mosaic) in mosaics.iter().enumerate() {
        let wrong = tile(&mosaics[(si + 1) % SCENES.len()], 2, 2);
        for k in 0..count {
            let (r, c) = (1 + k as u32 % 3, 1 + (k as u32 / 3) % 3);
            let origin = [(c * STRIDE) as f64, (r * STRIDE) as f64];
            let seed = seed0 + 100 * si as u64 + k as u64;
            let pb = pseudo_bev(mosaic, origin, cover, jitter, seed);
            let raster = Raster {
                rgb: pb.rgb.clone(),
                mask: pb.mask.clone(),
            };
            let start = std::time::Instant::now();
            let a = align(&raster, &tile(mosaic, r, c), None);
            time += start.elapsed().as_secs_f64();
            total += 1;
            let wrong_peak = align(&raster, &wrong, None).map_or(-1.0, |w| w.peak);
            let Some(a) = a else {
                println!("{} {k}: none", SCENES[si]);
                continue;
            };
            separated += (a.peak > wrong_peak) as usize;
            let (dth, ds, dt) = errors(&a, &pb, 512.0);
            let good = dth < 2.0 && ds < 0.02 && dt < 3.0;
            ok += good as usize;
            println!(
                "{} {k}: th {:.1} s {:.3} | dth {dth:.2}° ds {:.2}% dt {dt:.2}px peak {:.3} \
                 (wrong tile {wrong_peak:.3}) overlap {} {}",
                SCENES[si],
                pb.theta.to_degrees(),
                pb.scale,
                ds * 100.0,
                a.peak,
                a.valid_overlap_px,
                if good { "ok" } else { "FAIL" }
            );
        }
    }
    (ok, total, separated, time / total as f64)
}

#[test]
fn aligns_pseudo_bevs_twice_the_tile_side() {
    let (ok, total, separated, secs) = run(2.0, 48.0, 8, 1);
    println!(
        "2x cover: {ok}/{total} ok, peak separates {separated}/{total}, {:.1} ms wall each",
        secs * 1e3
    );
    assert!(ok as f64 >= 0.9 * total as f64);
    assert!(separated as f64 >= 0.9 * total as f64);
}

#[test]
fn aligns_pseudo_bevs_the_size_of_the_tile() {
    let (ok, total, separated, secs) = run(1.0, 24.0, 4, 7);
    println!(
        "1x cover: {ok}/{total} ok, peak separates {separated}/{total}, {:.1} ms wall each",
        secs * 1e3
    );
    assert!(ok as f64 >= 0.9 * total as f64);
    assert!(separated as f64 >= 0.9 * total as f64);
}

#[test]
fn a_hint_is_refined_and_a_wrong_one_loses_to_the_search() {
    let mosaic = load("0001-mosaic.jpg");
    let origin = [(2 * STRIDE) as f64, (2 * STRIDE) as f64];
    let pb = pseudo_bev(&mosaic, origin, 2.0, 48.0, 11);
    let raster = Raster {
        rgb: pb.rgb.clone(),
        mask: pb.mask.clone(),
    };
    let t = tile(&mosaic, 2, 2);
    let searched = align(&raster, &t, None).expect("aligns");
    // Near the truth (1°, 2 %, 6 px off): refined onto it.
    let near = Similarity2 {
        theta: pb.theta + 1f64.to_radians(),
        scale: pb.scale * 1.02,
        t: [pb.t[0] + 6.0, pb.t[1] - 6.0],
    };
    let a = align(&raster, &t, Some(near)).expect("aligns");
    let (dth, ds, dt) = errors(&a, &pb, 512.0);
    assert!(dth < 2.0 && ds < 0.02 && dt < 3.0, "{dth} {ds} {dt}");
    // Far from it: the searched alignment, with its correlation, still wins.
    let far = Similarity2 {
        theta: pb.theta + 1.0,
        scale: pb.scale * 0.8,
        t: [pb.t[0] + 150.0, pb.t[1]],
    };
    let b = align(&raster, &t, Some(far)).expect("aligns");
    assert!(b.peak >= searched.peak - 1e-6, "{b:?} {searched:?}");
    let (dth, _, dt) = errors(&b, &pb, 512.0);
    assert!(dth < 2.0 && dt < 3.0, "{dth} {dt}");
}

/// A 512 px BEV of 16 px lots, each built over or not by a hash of its index (reduced
/// modulo 4 in both axes when `period`: a 64 px street grid of identical blocks), with a
/// road between blocks; and its centre 256 px as the tile.
fn lots(period: bool) -> (Raster, RgbImage) {
    let bev = RgbImage::from_fn(512, 512, |x, y| {
        let (mut i, mut j) = (u64::from(x / 16), u64::from(y / 16));
        if period {
            (i, j) = (i % 4, j % 4);
        }
        let h = ((i * 0x9E37_79B9) ^ (j * 0x85EB_CA6B)).wrapping_mul(0xC2B2_AE35) >> 7;
        let road = x % 64 < 6 || y % 64 < 6;
        let v = if road {
            40
        } else if h % 3 == 0 {
            210
        } else {
            110
        };
        image::Rgb([v, v, v])
    });
    let tile = image::imageops::crop_imm(&bev, 128, 128, 256, 256).to_image();
    (Raster::full(bev), tile)
}

#[test]
fn the_margin_is_small_where_the_tile_repeats_and_large_where_it_does_not() {
    let (unique, tile) = lots(false);
    let a = align(&unique, &tile, None).expect("aligns");
    assert!(
        (a.t[0] + 128.0).abs() < 1.0 && (a.t[1] + 128.0).abs() < 1.0,
        "{a:?}"
    );
    let (grid, gtile) = lots(true);
    let b = align(&grid, &gtile, None).expect("aligns");
    println!("margin unique {:.3}, grid {:.3}", a.margin, b.margin);
    assert!(a.margin > 0.2, "{a:?}");
    assert!(b.margin < 0.05, "{b:?}");
}

#[test]
fn valid_overlap_counts_pixels_inside_the_tile() {
    let tile_img = load("0001-mosaic.jpg");
    let t = tile(&tile_img, 2, 2);
    let bev = Raster::full(t.clone());
    let sim = Sim {
        theta: 0.0,
        scale: 1.0,
        t: [256.0, 0.0],
    };
    assert_eq!(overlap(&bev, &bev.mask, &t, &sim), 256 * 512);
    let a = align(&bev, &t, None).expect("aligns to itself");
    assert!(
        a.t[0].abs() < 0.5 && a.t[1].abs() < 0.5 && (a.scale - 1.0).abs() < 1e-3,
        "{a:?}"
    );
    assert!(
        a.theta.min(2.0 * PI - a.theta) < 1e-3 && a.peak > 0.99,
        "{a:?}"
    );
    assert_eq!(a.valid_overlap_px, 512 * 512);
}

#[test]
fn degenerate_inputs_give_none() {
    let tile_img = RgbImage::new(64, 64);
    assert!(
        align(
            &Raster {
                rgb: RgbImage::new(0, 0),
                mask: Vec::new()
            },
            &tile_img,
            None
        )
        .is_none()
    );
    assert!(
        align(
            &Raster {
                rgb: RgbImage::new(64, 64),
                mask: vec![true; 5]
            },
            &tile_img,
            None
        )
        .is_none()
    );
    assert!(
        align(
            &Raster::full(RgbImage::new(64, 64)),
            &RgbImage::new(0, 0),
            None
        )
        .is_none()
    );
    assert!(align(&Raster::full(RgbImage::new(64, 64)), &tile_img, None).is_none());
    let holes = Raster {
        rgb: RgbImage::new(64, 64),
        mask: vec![false; 64 * 64],
    };
    assert!(align(&holes, &tile_img, None).is_none());
}
