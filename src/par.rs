//! Data parallelism: rayon natively, a plain loop in wasm. Results come back in index order, so
//! they are the same either way.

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
