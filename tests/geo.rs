//! Geodesy against reference values computed outside the project.
//!
//! UTM: pyproj 3.7.2 with PROJ 9.5.1, `Transformer.from_crs("EPSG:4326", "EPSG:326zz"/"EPSG:327zz")`.
//! Web Mercator pixels: the same pyproj to EPSG:3857 metres, scaled to 256·2^z pixels; tile
//! numbers and bounds: the `mercantile` 1.2 Python package. East/north: a PROJ pipeline
//! `cart` + `topocentric` (exact tangent-plane ENU). Metres per pixel: the OpenStreetMap wiki
//! "Zoom levels" table (156543.03 m/px at zoom 0 on the equator, times cos(lat)).
#![cfg(not(target_arch = "wasm32"))]

use uavloc::geo::*;

/// (name, lat, lon, zone, north, easting, northing) from pyproj.
const UTM_REF: &[(&str, f64, f64, u8, bool, f64, f64)] = &[
    (
        "wuhan",
        30.52151,
        114.35712,
        50,
        true,
        246399.8026,
        3379546.9416,
    ),
    (
        "capetown",
        -33.92487,
        18.42406,
        34,
        false,
        261877.8164,
        6243185.5892,
    ),
    ("london", 51.5, -0.1, 30, true, 701277.6651, 5709417.1248),
    ("bergen", 60.0, 5.5, 32, true, 304838.8273, 6656575.8591),
    ("svalbard", 78.2, 15.6, 33, true, 513696.9454, 8680760.0532),
    (
        "edge_in_33",
        47.0,
        11.99,
        33,
        true,
        271170.2513,
        5209562.0337,
    ),
    (
        "quito",
        -0.0001,
        -78.5,
        17,
        false,
        778276.3168,
        9999988.9364,
    ),
    ("nz", -45.0, 170.0, 59, false, 421184.6971, 5016563.2317),
    (
        "nevada_in_10",
        40.0,
        -119.5,
        10,
        true,
        798791.5570,
        4433627.3403,
    ),
    ("equator", 0.0, 0.0, 31, true, 166021.4431, 0.0000),
    (
        "south_in_north",
        -0.5,
        30.0,
        36,
        true,
        166034.0983,
        -55341.3882,
    ),
];

/// Names whose reference uses a zone other than the standard one (the override).
const OVERRIDDEN: &[&str] = &["edge_in_33", "nevada_in_10", "south_in_north"];

#[test]
fn utm_matches_proj_in_both_directions() {
    for &(name, lat, lon, number, north, e, n) in UTM_REF {
        let p = LatLon::new(lat, lon);
        let zone = UtmZone { number, north };
        if !OVERRIDDEN.contains(&name) {
            assert_eq!(UtmZone::of(p).unwrap(), zone, "{name}: standard zone");
            assert_eq!(to_utm(p).unwrap().zone, zone, "{name}");
        }
        let u = to_utm_in(p, zone).unwrap();
        assert!(
            (u.easting - e).abs() < 1e-3,
            "{name}: easting {} vs {e}",
            u.easting
        );
        assert!(
            (u.northing - n).abs() < 1e-3,
            "{name}: northing {} vs {n}",
            u.northing
        );
        let back = from_utm(u).unwrap();
        assert!(
            (back.lat - lat).abs() < 1e-9,
            "{name}: lat {} vs {lat}",
            back.lat
        );
        assert!(
            (back.lon - lon).abs() < 1e-9,
            "{name}: lon {} vs {lon}",
            back.lon
        );
    }
}

#[test]
fn utm_rejects_bad_input() {
    assert!(matches!(
        to_utm(LatLon::new(85.0, 0.0)),
        Err(GeoError::OutsideUtm(_))
    ));
    assert!(matches!(
        to_utm(LatLon::new(f64::NAN, 0.0)),
        Err(GeoError::BadLatitude(_))
    ));
    assert!(matches!(
        to_utm(LatLon::new(0.0, 181.0)),
        Err(GeoError::BadLongitude(_))
    ));
    let bad = UtmZone {
        number: 61,
        north: true,
    };
    assert!(matches!(
        to_utm_in(LatLon::new(0.0, 0.0), bad),
        Err(GeoError::BadZone(61))
    ));
    let u = Utm {
        zone: UtmZone {
            number: 31,
            north: true,
        },
        easting: f64::INFINITY,
        northing: 0.0,
    };
    assert!(from_utm(u).is_err());
}

#[test]
fn web_mercator_pixels_and_tiles_match_references() {
    // (lat, lon, zoom, px, py, tile, bounds w s e n)
    let refs = [
        (
            30.52151,
            114.35712,
            19,
            109744288.519509,
            55149800.541906,
            (428688, 215428),
            [114.356689453, 30.521455799, 114.357376099, 30.522047300],
        ),
        (
            -33.92487,
            18.42406,
            17,
            18494462.856761,
            20142050.828260,
            (72243, 78679),
            [18.421325684, -33.925129700, 18.424072266, -33.922850645],
        ),
        (
            51.5,
            -0.1,
            0,
            127.928889,
            85.134988,
            (0, 0),
            [-180.0, -85.051128780, 180.0, 85.051128780],
        ),
        (
            85.0,
            -179.9,
            5,
            2.275556,
            13.417798,
            (0, 0),
            [-180.0, 83.979259499, -168.75, 85.051128780],
        ),
    ];
    for (lat, lon, z, px, py, tile, b) in refs {
        let p = LatLon::new(lat, lon);
        let (x, y) = to_global_px(p, z).unwrap();
        assert!(
            (x - px).abs() < 1e-5 && (y - py).abs() < 1e-5,
            "px of {p:?}: {x}, {y}"
        );
        let q = from_global_px(x, y, z).unwrap();
        assert!(
            (q.lat - lat).abs() < 1e-10 && (q.lon - lon).abs() < 1e-10,
            "{q:?}"
        );
        assert_eq!(tile_of(p, z).unwrap(), tile);
        let bb = tile_bounds(tile.0, tile.1, z).unwrap();
        for (got, want) in [bb.west, bb.south, bb.east, bb.north].into_iter().zip(b) {
            assert!(
                (got - want).abs() < 1e-8,
                "bounds of {tile:?}: {got} vs {want}"
            );
        }
    }
    assert!(to_global_px(LatLon::new(0.0, 0.0), 31).is_err());
}

#[test]
fn mercator_metres_per_pixel_follow_the_osm_table() {
    assert!((mercator_mpp(0.0, 0).unwrap() - 156543.03).abs() < 0.01);
    assert!((mercator_mpp(0.0, 19).unwrap() - 0.2986).abs() < 1e-4);
    assert!((mercator_mpp(60.0, 19).unwrap() - 0.2986 / 2.0).abs() < 1e-4);
    assert!(mercator_mpp(91.0, 19).is_err());
}

#[test]
fn east_north_matches_proj_topocentric() {
    let cases = [
        (
            (30.52151, 114.35712),
            (30.526, 114.361),
            372.376732,
            497.773712,
        ),
        (
            (-33.92487, 18.42406),
            (-33.93, 18.41),
            -1299.994579,
            -569.114140,
        ),
    ];
    for ((a0, a1), (b0, b1), e, n) in cases {
        let (ge, gn) = east_north(LatLon::new(a0, a1), LatLon::new(b0, b1));
        assert!(
            (ge - e).abs() < 1e-5 && (gn - n).abs() < 1e-5,
            "{ge} {gn} vs {e} {n}"
        );
    }
}

#[test]
fn headings_are_compass_degrees() {
    assert_eq!(heading_deg(0.0, 1.0), 0.0);
    assert!((heading_deg(1.0, 0.0) - 90.0).abs() < 1e-12);
    assert!((heading_deg(0.0, -1.0) - 180.0).abs() < 1e-12);
    assert!((heading_deg(-1.0, 0.0) - 270.0).abs() < 1e-12);
    assert!((heading_deg(-1.0, 1.0) - 315.0).abs() < 1e-12);
    assert!((heading_diff_deg(359.0, 1.0) - 2.0).abs() < 1e-12);
    assert!((heading_diff_deg(10.0, 190.0) - 180.0).abs() < 1e-12);
    assert!((heading_diff_deg(-30.0, 30.0) - 60.0).abs() < 1e-12);
    assert_eq!(normalize_deg(-0.0), 0.0);
    assert!((normalize_deg(725.0) - 5.0).abs() < 1e-12);
}

#[test]
fn east_north_inverts() {
    // The PROJ case above, backwards.
    let o = LatLon::new(30.52151, 114.35712);
    let p = from_east_north(o, 372.376732, 497.773712);
    assert!(
        (p.lat - 30.526).abs() < 1e-9 && (p.lon - 114.361).abs() < 1e-9,
        "{p:?}"
    );
    for (e, n) in [(0.0, 0.0), (-2500.0, 1200.0), (800.0, -3000.0)] {
        let (ge, gn) = east_north(o, from_east_north(o, e, n));
        assert!(
            (ge - e).abs() < 1e-6 && (gn - n).abs() < 1e-6,
            "{ge} {gn} vs {e} {n}"
        );
    }
}

#[test]
fn a_grid_map_is_exact_on_an_affine_map_and_undefined_where_a_corner_is() {
    // An affine map is bilinear, so the grid reproduces it anywhere, also in the partial last
    // cell (100 px at a step of 16) and at the far edge.
    let f = |u: f64, v: f64| [3.0 + 0.5 * u - 0.25 * v, -7.0 + 0.125 * u + 2.0 * v];
    let m = GridMap::new(100, 40, 16, |u, v| Some(f(u, v)));
    assert!(m.complete());
    for (u, v) in [
        (0.5, 0.5),
        (17.3, 9.9),
        (99.5, 39.5),
        (100.0, 40.0),
        (63.0, 31.0),
    ] {
        let (got, want) = (m.at(u, v).unwrap(), f(u, v));
        assert!(
            (got[0] - want[0]).abs() < 1e-9 && (got[1] - want[1]).abs() < 1e-9,
            "({u}, {v}): {got:?} vs {want:?}"
        );
    }
    // A map undefined right of u = 40: the cells touching it are undefined, the others not.
    let m = GridMap::new(100, 40, 16, |u, v| (u < 40.0).then(|| f(u, v)));
    assert!(!m.complete());
    assert!(m.at(10.0, 10.0).is_some());
    assert!(m.at(40.0, 10.0).is_none());
    assert!(m.at(90.0, 30.0).is_none());
}
