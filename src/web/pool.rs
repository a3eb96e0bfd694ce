//! The page's pool of Web Workers behind [`crate::par::jobs`] (www/pool.js holds the protocol).
//! In the pipeline's worker, [`run`] hands a stage's encoded context and jobs to
//! `self.uavlocPool.run`, which blocks until the pool's workers have answered and returns their
//! answers in job order, or `null` when the pool failed (it has then posted a warning naming the
//! stage and the worker, and the jobs run here instead). In each pool worker, [`pool_context`]
//! keeps the context it was sent last and [`pool_job`] runs a job on it.

use crate::par::{self, Jobs};
use std::{any::Any, cell::RefCell, future::Future, pin::Pin, rc::Rc};
use wasm_bindgen::{JsCast, prelude::*};

/// `jobs` of `ctx`'s stage run by the page's pool; `None` where there is no pool or it failed.
pub(crate) fn run<C: Jobs>(ctx: &C, jobs: &[C::Job]) -> Option<Vec<C::Out>> {
    let pool = js_sys::Reflect::get(&js_sys::global(), &"uavlocPool".into()).ok()?;
    let run: js_sys::Function = js_sys::Reflect::get(&pool, &"run".into())
        .ok()?
        .dyn_into()
        .ok()?;
    let bytes = |v: Vec<u8>| js_sys::Uint8Array::from(v.as_slice());
    let encoded = js_sys::Array::new();
    for j in jobs {
        encoded.push(&bytes(par::encode(j).ok()?));
    }
    let args = js_sys::Array::of3(&C::STAGE.into(), &bytes(par::encode(ctx).ok()?), &encoded);
    let answers: js_sys::Array = run.apply(&pool, &args).ok()?.dyn_into().ok()?;
    let decoded: Result<Vec<C::Out>, String> = answers
        .iter()
        .map(|a| par::decode(&js_sys::Uint8Array::new(&a).to_vec(), C::STAGE))
        .collect();
    decoded
        .map_err(|e| web_sys::console::warn_1(&format!("the pool's answer: {e}").into()))
        .ok()
}

type Decode = fn(&[u8]) -> Result<Rc<dyn Any>, String>;
type Answer = Pin<Box<dyn Future<Output = Result<Vec<u8>, String>>>>;
type Run = fn(Rc<dyn Any>, Vec<u8>) -> Answer;

fn decode_context<C: Jobs + 'static>(bytes: &[u8]) -> Result<Rc<dyn Any>, String> {
    let what = format!("the {} context", C::STAGE);
    Ok(Rc::new(par::decode::<C>(bytes, &what)?))
}

fn run_job<C: Jobs + 'static>(ctx: Rc<dyn Any>, job: Vec<u8>) -> Answer {
    Box::pin(async move {
        let ctx = ctx
            .downcast_ref::<C>()
            .ok_or("the context is of another stage")?;
        par::run_encoded_async(ctx, &job).await
    })
}

/// The stages the pool runs, by [`Jobs::STAGE`].
fn stage(name: &str) -> Result<(Decode, Run), String> {
    use crate::{
        gallery::Describe,
        localize::matcher::learned::Learned,
        localize::{Aligner, Duels, Queries, Renders},
        reconstruct::classical::{FrameFeatures, PairChecks, PairMatches},
        reconstruct::dense::DepthMaps,
    };
    fn of<C: Jobs + 'static>() -> (Decode, Run) {
        (decode_context::<C>, run_job::<C>)
    }
    match name {
        n if n == Aligner::STAGE => Ok(of::<Aligner<'static>>()),
        n if n == Describe::STAGE => Ok(of::<Describe<'static>>()),
        n if n == Renders::STAGE => Ok(of::<Renders<'static>>()),
        n if n == Duels::STAGE => Ok(of::<Duels<'static>>()),
        n if n == DepthMaps::STAGE => Ok(of::<DepthMaps<'static>>()),
        n if n == FrameFeatures::STAGE => Ok(of::<FrameFeatures<'static>>()),
        n if n == PairMatches::STAGE => Ok(of::<PairMatches<'static>>()),
        n if n == PairChecks::STAGE => Ok(of::<PairChecks<'static>>()),
        n if n == Learned::STAGE => Ok(of::<Learned>()),
        n if n == Queries::STAGE => Ok(of::<Queries<'static>>()),
        _ => Err(format!("the pool runs no stage called {name:?}")),
    }
}

thread_local! {
    /// The stage and context of this pool worker's jobs.
    static HELD: RefCell<Option<(String, Rc<dyn Any>)>> = const { RefCell::new(None) };
}

/// Keeps `bytes` as the context of the `stage` jobs that follow (pool workers only).
#[wasm_bindgen(js_name = poolContext)]
pub fn pool_context(stage_name: &str, bytes: &[u8]) -> Result<(), JsError> {
    let ctx = stage(stage_name).and_then(|(decode, _)| decode(bytes));
    HELD.with(|h| {
        *h.borrow_mut() = None;
        let ctx = ctx.map_err(|e| JsError::new(&e))?;
        *h.borrow_mut() = Some((stage_name.to_string(), ctx));
        Ok(())
    })
}

/// Runs one encoded `stage` job on the context last kept; its encoded answer (pool workers
/// only). Asynchronous: a job may wait for its device (WebGPU's reads).
#[wasm_bindgen(js_name = poolJob)]
pub async fn pool_job(stage_name: String, job: Vec<u8>) -> Result<Vec<u8>, JsError> {
    let (_, run) = stage(&stage_name).map_err(|e| JsError::new(&e))?;
    let ctx = HELD
        .with_borrow(|h| {
            h.as_ref()
                .filter(|(s, _)| *s == stage_name)
                .map(|(_, c)| c.clone())
        })
        .ok_or_else(|| JsError::new(&format!("{stage_name}: no context was kept")))?;
    run(ctx, job).await.map_err(|e| JsError::new(&e))
}
