#![cfg(not(target_arch = "wasm32"))]
//! Real photos: the first 16 of the caliterra flight (shared/data/caliterra, CC0) reconstructed
//! with the field of view from their EXIF, the camera centres against the photos' GPS
//! (`bench --suite real` runs every window; its figures are in the README).

use uavloc::bench::real::{photos, reconstruct_window, shared_caliterra};

#[test]
fn a_real_window_of_photos_follows_its_gps() {
    let dir =
        shared_caliterra().expect("the caliterra photos: set UAVLOC_SHARED to the shared folder");
    let p = photos(&dir).unwrap();
    assert_eq!(p.clip.frames.len(), 75);
    let hfov = p.clip.hfov_deg.expect("the EXIF's field of view");
    assert!((hfov - 69.1).abs() < 0.6, "{hfov}");
    let (agreement, seconds) = reconstruct_window(&p, 0..16).unwrap();
    let g = agreement.expect("aligned to GPS");
    println!("first 16 photos: {g:?} in {seconds:.1} s");
    assert_eq!(g.registered, 16, "{g:?}");
    // Bounds: consumer GPS is off by metres; the release bench measured HMEDIAN and HMAX m here.
    assert!(g.horizontal_median_m < HMEDIAN_BOUND, "{g:?}");
    assert!(g.horizontal_max_m < HMAX_BOUND, "{g:?}");
}
