#![cfg(not(target_arch = "wasm32"))]
//! Real photos: the first 16 of the caliterra flight (shared/data/caliterra, CC0) reconstructed
//! with the field of view from their EXIF, the camera centres against the photos' GPS
//! (`bench --suite real` runs every window; its figures are in the README).

use uavloc::bench::real::{
    colmap_centres, colmap_fixture, colmap_in_metres, photos, reconstruct_window, shared_caliterra,
};

#[test]
fn a_real_window_of_photos_follows_its_gps() {
    let dir =
        shared_caliterra().expect("the caliterra photos: set UAVLOC_SHARED to the shared folder");
    let p = photos(&dir).unwrap();
    assert_eq!(p.clip.frames.len(), 75);
    let hfov = p.clip.hfov_deg.expect("the EXIF's field of view");
    assert!((hfov - 69.1).abs() < 0.6, "{hfov}");
    let colmap = colmap_centres(&colmap_fixture()).unwrap();
    let (reference, gps_error) = colmap_in_metres(&colmap, &p.clip.names, &p.fixes).unwrap();
    let w = reconstruct_window(&p, 0..16, Some(&reference)).unwrap();
    let g = w.gps.clone().expect("aligned to GPS");
    println!("first 16 photos: {w:?}; the GPS against COLMAP: median {gps_error:.2} m");
    assert_eq!(g.registered, 16, "{g:?}");
    // Consumer GPS is off by metres: `bench --suite real` measured 3.68 m median and 7.20 m at
    // most for this window (2026-12-20); the bounds leave 60 % for another machine's rounding
    // of the RANSAC draws, and fail on a reconstruction that bends or a wrong field of view.
    assert!(g.horizontal_median_m < 6.0, "{g:?}");
    assert!(g.horizontal_max_m < 12.0, "{g:?}");
    // Against COLMAP 3.8's centres (tests/data/caliterra) the bench measured 0.16 m median and
    // 0.52 m at most here: the GPS figures above are mostly the GPS's own error (it is 12.6 m
    // from COLMAP's track over the flight, median).
    let (median, max) = w.colmap_m.expect("aligned to COLMAP");
    assert!(median < 0.5 && max < 1.5, "{w:?}");
    // The drone climbs over these 16 photos: 29.7 m by their GPS altitude (317.3 to 347.0 m),
    // 23.0 m by the reconstruction measured (GPS altitude is the noisier).
    let climb = g.height_m.1 - g.height_m.0;
    assert!((15.0..35.0).contains(&climb), "{g:?}");
}
