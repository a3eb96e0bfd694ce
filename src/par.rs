//! Data parallelism. [`map`]: rayon natively, a plain loop in wasm. [`jobs`]: a stage's
//! self-contained work items, through [`map`] natively and, in the page, through its pool of
//! Web Workers when it has one (`web::pool`, www/pool.js): the stage's context and each job are
//! encoded once ([`encode`]), run by [`Jobs::run`] in another wasm instance, and come back in
//! job order, so the answer is the same bytes either way. The encoding is postcard: compact and
//! exact for floats.

use serde::{Serialize, de::DeserializeOwned};

/// `f(0), f(1), …, f(n − 1)`.
pub fn map<R: Send>(n: usize, f: impl Fn(usize) -> R + Sync + Send) -> Vec<R> {
    #[cfg(not(target_arch = "wasm32"))]
    {
        use rayon::prelude::*;
        (0..n).into_par_iter().map(f).collect()
    }
    #[cfg(target_arch = "wasm32")]
    {
        (0..n).map(f).collect()
    }
}

/// A stage's independent work: `self` is what every job shares (sent once to each worker), a
/// [`Jobs::Job`] what one job adds.
pub trait Jobs: Serialize + DeserializeOwned + Sync {
    /// The stage's name, which the pool's workers dispatch on and its messages name.
    const STAGE: &'static str;
    type Job: Serialize + DeserializeOwned + Sync;
    type Out: Serialize + DeserializeOwned + Send;
    fn run(&self, job: &Self::Job) -> Self::Out;
    /// [`Jobs::run`] where a job may wait for its device: how a pool's worker runs it (WebGPU's
    /// reads are asynchronous in a page). The same answer.
    fn run_async(&self, job: &Self::Job) -> impl std::future::Future<Output = Self::Out> {
        std::future::ready(self.run(job))
    }
    /// Whether even one job goes to the pool (where its worker has a device this one cannot
    /// use, e.g. the learned matcher's WebGPU), not only several.
    fn pooled_alone(&self) -> bool {
        false
    }
    /// Whether the jobs can run in another worker; `false` where they need state only this one
    /// holds (the learned matcher's weights and feature cache).
    fn portable(&self) -> bool {
        true
    }
}

/// Every job of `ctx`'s stage, in order.
pub fn jobs<C: Jobs>(ctx: &C, jobs: &[C::Job]) -> Vec<C::Out> {
    #[cfg(target_arch = "wasm32")]
    if (jobs.len() > 1 || ctx.pooled_alone())
        && ctx.portable()
        && let Some(out) = crate::web::pool::run(ctx, jobs)
    {
        return out;
    }
    #[cfg(not(target_arch = "wasm32"))]
    if ctx.portable() && THROUGH_BYTES.load(std::sync::atomic::Ordering::Relaxed) {
        return far(ctx, jobs).unwrap_or_else(|e| panic!("{e}"));
    }
    map(jobs.len(), |k| ctx.run(&jobs[k]))
}

#[cfg(not(target_arch = "wasm32"))]
static THROUGH_BYTES: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// With `on`, every [`jobs`] call (of a [`Jobs::portable`] stage) runs as the page's pool runs it:
/// the context and each job through their bytes, decoded, run, the answers decoded. For the
/// tests that check a stage's jobs are self-contained (`tests/pool.rs`); native only.
#[cfg(not(target_arch = "wasm32"))]
pub fn through_bytes(on: bool) {
    THROUGH_BYTES.store(on, std::sync::atomic::Ordering::Relaxed);
}

/// `jobs` of `ctx`'s stage as another wasm instance runs them.
#[cfg(not(target_arch = "wasm32"))]
fn far<C: Jobs>(ctx: &C, jobs: &[C::Job]) -> Result<Vec<C::Out>, String> {
    let far: C = decode(&encode(ctx)?, &format!("the {} context", C::STAGE))?;
    jobs.iter()
        .map(|j| decode(&run_encoded(&far, &encode(j)?)?, C::STAGE))
        .collect()
}

/// The bytes a context, a job or an answer travels as.
pub fn encode<T: Serialize + ?Sized>(v: &T) -> Result<Vec<u8>, String> {
    postcard::to_allocvec(v).map_err(|e| format!("cannot encode: {e}"))
}

/// What [`encode`] encoded; `what` names it in the error.
pub fn decode<T: DeserializeOwned>(bytes: &[u8], what: &str) -> Result<T, String> {
    postcard::from_bytes(bytes)
        .map_err(|e| format!("{what}: cannot decode {} bytes: {e}", bytes.len()))
}

/// One encoded job of `ctx` run as a pool's worker runs it: decoded, run, its answer encoded.
pub fn run_encoded<C: Jobs>(ctx: &C, job: &[u8]) -> Result<Vec<u8>, String> {
    let job: C::Job = decode(job, &format!("{} job", C::STAGE))?;
    encode(&ctx.run(&job))
}

/// [`run_encoded`] through [`Jobs::run_async`].
pub async fn run_encoded_async<C: Jobs>(ctx: &C, job: &[u8]) -> Result<Vec<u8>, String> {
    let job: C::Job = decode(job, &format!("{} job", C::STAGE))?;
    encode(&ctx.run_async(&job).await)
}

/// An image that a stage's jobs share: borrowed natively, its pixels when it travels.
#[derive(Serialize, serde::Deserialize)]
pub struct Pixels<'a>(#[serde(with = "rgb_cow")] pub std::borrow::Cow<'a, image::RgbImage>);

mod rgb_cow {
    use image::RgbImage;
    use serde::{Deserializer, Serializer};
    use std::borrow::Cow;

    #[allow(clippy::ptr_arg)] // The signature serde's `with` asks for.
    pub fn serialize<S: Serializer>(im: &Cow<'_, RgbImage>, s: S) -> Result<S::Ok, S::Error> {
        super::rgb::serialize(im, s)
    }

    pub fn deserialize<'de, 'a, D: Deserializer<'de>>(d: D) -> Result<Cow<'a, RgbImage>, D::Error> {
        super::rgb::deserialize(d).map(Cow::Owned)
    }
}

/// An RGB image as serde sees it: width, height, the pixels as bytes
/// (`#[serde(with = "crate::par::rgb")]`).
pub mod rgb {
    use image::RgbImage;
    use serde::{Deserialize, Deserializer, Serialize, Serializer, de::Error};

    pub fn serialize<S: Serializer>(im: &RgbImage, s: S) -> Result<S::Ok, S::Error> {
        (
            im.width(),
            im.height(),
            serde_bytes::Bytes::new(im.as_raw()),
        )
            .serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<RgbImage, D::Error> {
        let (w, h, px) = <(u32, u32, serde_bytes::ByteBuf)>::deserialize(d)?;
        RgbImage::from_raw(w, h, px.into_vec())
            .ok_or_else(|| D::Error::custom(format!("{w}×{h} image with the wrong pixel count")))
    }
}

#[cfg(all(test, not(target_arch = "wasm32")))]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Serialize, Deserialize)]
    struct Scaled {
        by: f64,
        #[serde(with = "rgb")]
        im: image::RgbImage,
    }

    impl Jobs for Scaled {
        const STAGE: &'static str = "test";
        type Job = (u32, u32);
        type Out = (f64, [u8; 3]);
        fn run(&self, &(x, y): &(u32, u32)) -> (f64, [u8; 3]) {
            (self.by / f64::from(x + 1), self.im.get_pixel(x, y).0)
        }
    }

    #[test]
    fn a_job_through_bytes_gives_the_same_answer() {
        let im = image::RgbImage::from_fn(5, 3, |x, y| image::Rgb([x as u8, y as u8, 7]));
        let ctx = Scaled { by: 1.0 / 3.0, im };
        let work: Vec<(u32, u32)> = vec![(0, 0), (4, 2), (2, 1)];
        let direct = jobs(&ctx, &work);
        assert_eq!(direct, far(&ctx, &work).unwrap());
        assert_eq!(direct[1], (1.0 / 15.0, [4, 2, 7]));
    }

    #[test]
    fn bad_bytes_are_named() {
        let e = decode::<Scaled>(&[1, 2], "alignment context")
            .err()
            .unwrap();
        assert!(
            e.starts_with("alignment context: cannot decode 2 bytes"),
            "{e}"
        );
    }
}
