//! The University-1652 and SUES-200 readers on small fake trees of files.
#![cfg(not(target_arch = "wasm32"))]

use std::path::Path;
use uavloc::datasets::{self, DatasetError};

fn touch(p: &Path) {
    std::fs::create_dir_all(p.parent().unwrap()).unwrap();
    std::fs::write(p, b"x").unwrap();
}

#[test]
fn university1652_clips_are_consecutive_frames_of_one_building() {
    let d = tempfile::tempdir().unwrap();
    let r = d.path();
    for id in ["0001", "0002"] {
        for k in 1..=10 {
            touch(&r.join(format!("query_drone/{id}/image-{k:02}.jpeg")));
        }
    }
    touch(&r.join("query_drone/0002/notes.txt"));
    for id in ["0001", "0002", "0777"] {
        touch(&r.join(format!("gallery_satellite/{id}/{id}.jpg")));
    }
    let s = datasets::university1652(r, 4).unwrap();
    assert_eq!(
        s.gallery.len(),
        3,
        "distractor buildings stay in the gallery"
    );
    // 10 frames in clips of 4: 4 + 4 + 2.
    assert_eq!(s.queries.len(), 6);
    assert_eq!(s.queries[0].id, "0001");
    let names: Vec<String> = s.queries[1]
        .frames
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into())
        .collect();
    assert_eq!(
        names,
        [
            "image-05.jpeg",
            "image-06.jpeg",
            "image-07.jpeg",
            "image-08.jpeg"
        ]
    );
    assert!(
        s.queries
            .iter()
            .all(|q| q.frames.iter().all(|f| f.extension().unwrap() == "jpeg"))
    );
}

#[test]
fn sues200_reads_one_height_in_natural_order() {
    let d = tempfile::tempdir().unwrap();
    let r = d.path();
    for k in [0, 1, 2, 10, 11] {
        touch(&r.join(format!("Testing/150/query_drone/0005/{k}.jpg")));
    }
    touch(&r.join("Testing/150/gallery_satellite/0005/0.png"));
    let s = datasets::sues200(r, 150, 50).unwrap();
    assert_eq!(s.queries.len(), 1);
    let names: Vec<String> = s.queries[0]
        .frames
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into())
        .collect();
    assert_eq!(names, ["0.jpg", "1.jpg", "2.jpg", "10.jpg", "11.jpg"]);
    assert!(matches!(
        datasets::sues200(r, 200, 50),
        Err(DatasetError::Missing(..))
    ));
}

#[test]
fn a_building_without_a_satellite_image_is_named() {
    let d = tempfile::tempdir().unwrap();
    let r = d.path();
    touch(&r.join("query_drone/0042/image-01.jpeg"));
    touch(&r.join("query_drone/0042/image-02.jpeg"));
    std::fs::create_dir_all(r.join("gallery_satellite")).unwrap();
    let e = datasets::university1652(r, 8).unwrap_err().to_string();
    assert!(
        e.contains("building 0042 has drone images but no satellite image"),
        "{e}"
    );
}
