//! The results on the page's Leaflet map (through the `leaflet` crate): the satellite layer, the
//! top-K candidate footprints coloured by score (the chosen one highlighted), the estimated
//! trajectory with per-frame heading arrows and hover cards, the ground truth, and the BEV
//! overlaid at its estimated footprint; each group can be toggled.
//!
//! Text from the user's files (image names) only ever reaches the page as `textContent`.

use crate::geo::{self, BBox, LatLon};
use js_sys::{Array, Object, Reflect};
use leaflet::{
    CircleMarker, Control, ImageOverlay, ImageOverlayOptions, LatLng, LatLngBounds, LayerGroup,
    Map, MapOptions, PolylineOptions, Rectangle, TileLayer, TileLayerOptions,
};
use serde::Deserialize;
use std::cell::RefCell;
use wasm_bindgen::prelude::*;

#[wasm_bindgen]
extern "C" {
    /// `L.control.layers(base, overlays)` (the crate binds only the base-layer form).
    #[wasm_bindgen(js_namespace = ["L", "control"], js_name = layers)]
    fn layers_control(base: &JsValue, overlays: &JsValue) -> Control;
}

/// `layer.bindTooltip(content)` with an element (the crate's `bind_tooltip_with_content` calls
/// a method Leaflet does not have).
fn bind_tooltip(layer: &JsValue, content: &JsValue) -> Result<(), JsValue> {
    let f: js_sys::Function = Reflect::get(layer, &"bindTooltip".into())?.dyn_into()?;
    f.call1(layer, content).map(|_| ())
}

/// What the page hands over to draw.
#[derive(Deserialize)]
pub struct MapView {
    frames: Vec<FrameView>,
    #[serde(default)]
    truth: Vec<TruthView>,
    /// The drone's own GNSS positions (not exact truth).
    #[serde(default)]
    gnss: Vec<LatLon>,
    #[serde(default)]
    candidates: Vec<CandidateView>,
    overlay: Option<OverlayView>,
}

#[derive(Deserialize)]
struct FrameView {
    lat: Option<f64>,
    lon: Option<f64>,
    heading_deg: Option<f64>,
    image: String,
    t: Option<f64>,
    /// A URL of the frame's thumbnail (a blob: URL made by the page).
    thumb: Option<String>,
}

#[derive(Deserialize)]
struct TruthView {
    lat: f64,
    lon: f64,
    heading_deg: f64,
}

#[derive(Deserialize)]
struct CandidateView {
    id: String,
    rank: usize,
    score: f64,
    chosen: bool,
    bounds: BBox,
}

#[derive(Deserialize)]
struct OverlayView {
    url: String,
    bounds: BBox,
}

struct State {
    map: Map,
    satellite: TileLayer,
    layers: Vec<LayerGroup>,
    control: Option<Control>,
}

thread_local! {
    static STATE: RefCell<Option<State>> = const { RefCell::new(None) };
}

/// Creates the map in element `id` (once; later calls change the satellite layer) with the XYZ
/// `satellite_url` template (native up to `max_zoom`, requested only inside `bounds`, a
/// `{west, south, east, north}` or null), viewing `lat`/`lon` at `zoom` (NaN: keep the view).
#[wasm_bindgen(js_name = initMap)]
pub fn init_map(
    id: &str,
    satellite_url: &str,
    max_zoom: f64,
    bounds: JsValue,
    lat: f64,
    lon: f64,
    zoom: f64,
) -> Result<(), JsValue> {
    let bounds: Option<BBox> = serde_wasm_bindgen::from_value(bounds)
        .map_err(|e| JsValue::from_str(&format!("map bounds: {e}")))?;
    STATE.with(|st| {
        let mut st = st.borrow_mut();
        let opts = TileLayerOptions::new();
        opts.set_max_zoom(24.0);
        opts.set_max_native_zoom(max_zoom);
        if let Some(b) = &bounds {
            opts.set_bounds(latlng_bounds(b));
        }
        let satellite = TileLayer::new_options(satellite_url, &opts);
        match st.as_mut() {
            Some(s) => {
                s.map.remove_layer(&s.satellite);
                satellite.add_to(&s.map);
                s.satellite = satellite;
                if lat.is_finite() && lon.is_finite() {
                    s.map.set_view(&LatLng::new(lat, lon), zoom);
                }
            }
            None => {
                let mo = MapOptions::new();
                mo.set_max_zoom(24.0);
                let map = Map::new(id, &mo)?;
                map.set_view(&LatLng::new(lat, lon), zoom);
                satellite.add_to(&map);
                *st = Some(State {
                    map,
                    satellite,
                    layers: Vec::new(),
                    control: None,
                });
            }
        }
        Ok(())
    })
}

/// Runs `f` on the map; an error when it is not initialised.
pub(super) fn with_map<R>(f: impl FnOnce(&Map) -> R) -> Result<R, JsValue> {
    STATE.with(|st| {
        let st = st.borrow();
        let s = st.as_ref().ok_or("the map is not initialised")?;
        Ok(f(&s.map))
    })
}

/// The map's current view as `{west, south, east, north}` (the search area "as seen").
#[wasm_bindgen(js_name = mapBounds)]
pub fn map_bounds() -> Result<JsValue, JsValue> {
    with_map(|map| {
        let b = map.get_bounds();
        let (sw, ne) = (b.get_south_west(), b.get_north_east());
        let bbox = BBox {
            west: sw.lng(),
            south: sw.lat(),
            east: ne.lng(),
            north: ne.lat(),
        };
        serde_wasm_bindgen::to_value(&bbox).map_err(|e| JsValue::from_str(&e.to_string()))
    })?
}

/// Draws a run's results (replacing the previous run's) and fits the view to them.
#[wasm_bindgen(js_name = showResults)]
pub fn show_results(view: JsValue) -> Result<(), JsValue> {
    let v: MapView = serde_wasm_bindgen::from_value(view)
        .map_err(|e| JsValue::from_str(&format!("map view: {e}")))?;
    STATE.with(|st| {
        let mut st = st.borrow_mut();
        let s = st.as_mut().ok_or("the map is not initialised")?;
        for l in s.layers.drain(..) {
            s.map.remove_layer(&l);
        }
        if let Some(c) = s.control.take() {
            c.remove();
        }
        let mut extent: Option<BBox> = None;
        let overlays = Object::new();
        let mut add = |name: &str, group: LayerGroup| -> Result<(), JsValue> {
            group.add_to(&s.map);
            Reflect::set(&overlays, &name.into(), &group)?;
            s.layers.push(group);
            Ok(())
        };
        add(
            "Candidates (top-K)",
            candidates(&v.candidates, &mut extent)?,
        )?;
        if let Some(o) = &v.overlay {
            let g = LayerGroup::new();
            let io = ImageOverlayOptions::new();
            io.set_opacity(0.85);
            let img = ImageOverlay::new_with_options(&o.url, &latlng_bounds(&o.bounds), &io);
            g.add_layer(&img);
            add("BEV at its footprint", g)?;
        }
        if !v.truth.is_empty() {
            add("Ground truth", truth(&v.truth))?;
        }
        if !v.gnss.is_empty() {
            let g = LayerGroup::new();
            g.add_layer(&line(&v.gnss, "#ffd600", 2.0, Some("2 5")));
            add("Drone's GNSS (not exact truth)", g)?;
        }
        add("Estimated trajectory", trajectory(&v.frames, &mut extent)?)?;
        let control = layers_control(&Object::new(), &overlays);
        control.add_to(&s.map);
        s.control = Some(control);
        if let Some(e) = extent {
            s.map.fit_bounds(&latlng_bounds(&e));
        }
        Ok(())
    })
}

/// Grows a box to hold (lat, lon).
fn grow(e: &mut Option<BBox>, lat: f64, lon: f64) {
    let b = e.get_or_insert(BBox {
        west: lon,
        south: lat,
        east: lon,
        north: lat,
    });
    b.west = b.west.min(lon);
    b.east = b.east.max(lon);
    b.south = b.south.min(lat);
    b.north = b.north.max(lat);
}

fn latlng_bounds(b: &BBox) -> LatLngBounds {
    LatLngBounds::new(&LatLng::new(b.south, b.west), &LatLng::new(b.north, b.east))
}

/// Red (low) to green (high) by the score's place among the candidates.
fn score_colour(share: f64) -> String {
    let s = share.clamp(0.0, 1.0);
    format!(
        "rgb({},{},60)",
        (220.0 * (1.0 - s)) as u8,
        (60.0 + 160.0 * s) as u8
    )
}

fn candidates(list: &[CandidateView], extent: &mut Option<BBox>) -> Result<LayerGroup, JsValue> {
    let g = LayerGroup::new();
    let (lo, hi) = list
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |a, c| {
            (a.0.min(c.score), a.1.max(c.score))
        });
    // Draw the chosen one last so that it lies on top.
    let mut order: Vec<&CandidateView> = list.iter().collect();
    order.sort_by_key(|c| c.chosen);
    for c in order {
        let o = PolylineOptions::new();
        let share = if hi > lo {
            (c.score - lo) / (hi - lo)
        } else {
            1.0
        };
        o.set_color(if c.chosen {
            "#ffd400".into()
        } else {
            score_colour(share)
        });
        o.set_weight(if c.chosen { 4.0 } else { 1.5 });
        o.set_fill_opacity(if c.chosen { 0.08 } else { 0.03 });
        o.set_class_name(format!(
            "uavloc-candidate rank-{}{}",
            c.rank,
            if c.chosen { " chosen" } else { "" }
        ));
        let b = latlng_bounds(&c.bounds);
        grow(extent, c.bounds.south, c.bounds.west);
        grow(extent, c.bounds.north, c.bounds.east);
        let r = Rectangle::new_with_options(&b, &o);
        let card = text_card(&[format!("#{} tile {} — score {:.3}", c.rank, c.id, c.score)])?;
        bind_tooltip(&r, &card.into())?;
        g.add_layer(&r);
    }
    Ok(g)
}

/// A point `metres` along `heading_deg` from `p`.
fn ahead(p: LatLon, heading_deg: f64, metres: f64) -> LatLon {
    let h = heading_deg.to_radians();
    geo::from_east_north(p, metres * h.sin(), metres * h.cos())
}

/// A heading arrow: a shaft and two barbs, as one polyline path.
fn arrow(p: LatLon, heading_deg: f64, metres: f64) -> Array {
    let tip = ahead(p, heading_deg, metres);
    let l = ahead(tip, heading_deg + 150.0, metres * 0.35);
    let r = ahead(tip, heading_deg - 150.0, metres * 0.35);
    [p, tip, l, tip, r]
        .iter()
        .map(|q| JsValue::from(LatLng::new(q.lat, q.lon)))
        .collect()
}

fn line(points: &[LatLon], colour: &str, weight: f64, dash: Option<&str>) -> leaflet::Polyline {
    let o = PolylineOptions::new();
    o.set_color(colour.into());
    o.set_weight(weight);
    if let Some(d) = dash {
        o.set_dash_array(d.into());
    }
    let pts: Array = points
        .iter()
        .map(|q| JsValue::from(LatLng::new(q.lat, q.lon)))
        .collect();
    leaflet::Polyline::new_with_options(&pts, &o)
}

fn truth(frames: &[TruthView]) -> LayerGroup {
    let g = LayerGroup::new();
    let pts: Vec<LatLon> = frames.iter().map(|f| LatLon::new(f.lat, f.lon)).collect();
    g.add_layer(&line(&pts, "#00e5ff", 2.0, Some("6 4")));
    for (p, f) in pts.iter().zip(frames) {
        let o = PolylineOptions::new();
        o.set_color("#00e5ff".into());
        o.set_weight(1.5);
        g.add_layer(&leaflet::Polyline::new_with_options(
            &arrow(*p, f.heading_deg, 12.0),
            &o,
        ));
    }
    g
}

fn trajectory(frames: &[FrameView], extent: &mut Option<BBox>) -> Result<LayerGroup, JsValue> {
    let g = LayerGroup::new();
    let located: Vec<(usize, LatLon, &FrameView)> = frames
        .iter()
        .enumerate()
        .filter_map(|(i, f)| Some((i, LatLon::new(f.lat?, f.lon?), f)))
        .collect();
    let pts: Vec<LatLon> = located.iter().map(|l| l.1).collect();
    g.add_layer(&line(&pts, "#ff3d00", 3.0, None));
    for (i, p, f) in located {
        grow(extent, p.lat, p.lon);
        if let Some(h) = f.heading_deg {
            let o = PolylineOptions::new();
            o.set_color("#ff3d00".into());
            o.set_weight(2.0);
            o.set_interactive(false);
            g.add_layer(&leaflet::Polyline::new_with_options(&arrow(p, h, 15.0), &o));
        }
        let opts = Object::new();
        for (k, v) in [
            ("radius", JsValue::from(5.0)),
            ("color", "#ffffff".into()),
            ("weight", 1.5.into()),
            ("fillColor", "#ff3d00".into()),
            ("fillOpacity", 1.0.into()),
            ("className", "uavloc-frame".into()),
        ] {
            Reflect::set(&opts, &k.into(), &v)?;
        }
        let m = CircleMarker::new_with_options(&LatLng::new(p.lat, p.lon), &opts);
        let mut lines = vec![format!("frame {i}: {}", f.image)];
        if let Some(t) = f.t {
            lines.push(format!("t = {t:.2} s"));
        }
        lines.push(format!("{:.6}°, {:.6}°", p.lat, p.lon));
        if let Some(h) = f.heading_deg {
            lines.push(format!("heading {h:.1}°"));
        }
        let card = text_card(&lines)?;
        if let Some(url) = &f.thumb {
            let img = document()?.create_element("img")?;
            img.set_attribute("src", url)?;
            img.set_attribute("alt", "")?;
            img.set_class_name("uavloc-thumb");
            card.prepend_with_node_1(&img)?;
        }
        bind_tooltip(&m, &card.into())?;
        g.add_layer(&m);
    }
    Ok(g)
}

fn document() -> Result<web_sys::Document, JsValue> {
    web_sys::window()
        .and_then(|w| w.document())
        .ok_or_else(|| JsValue::from_str("no document"))
}

/// A card of text lines, built with `textContent` only.
fn text_card(lines: &[String]) -> Result<web_sys::Element, JsValue> {
    let doc = document()?;
    let card = doc.create_element("div")?;
    card.set_class_name("uavloc-card");
    for l in lines {
        let d = doc.create_element("div")?;
        d.set_text_content(Some(l));
        card.append_child(&d)?;
    }
    Ok(card)
}
