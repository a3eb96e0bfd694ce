//! `uavloc serve`: the web app, the scene and the models folder.

use super::*;

#[derive(clap::Args)]
pub(super) struct Args {
    #[arg(long, default_value_t = 8080)]
    port: u16,
    /// Scene folder served under /scene/ (default: out/demo when it exists).
    #[arg(long)]
    scene: Option<PathBuf>,
    /// The folder holding index.html, www/ and pkg/.
    #[arg(long, default_value = ".")]
    app: PathBuf,
    /// Address to listen on (0.0.0.0 exposes the app to the network).
    #[arg(long, default_value = "127.0.0.1")]
    host: String,
    /// The models folder served under /models/, for the page's learned matcher (default:
    /// where scripts/models.sh puts them, $UAVLOC_MODELS or ~/.cache/uavloc/models, when it
    /// exists).
    #[arg(long)]
    models: Option<PathBuf>,
}

pub(super) fn run(a: Args) -> Result<()> {
    let Args {
        port,
        scene,
        app,
        host,
        models,
    } = a;
    let scene = scene.or_else(|| {
        let d = PathBuf::from("out/demo");
        d.is_dir().then_some(d)
    });
    if let Some(d) = &scene {
        anyhow::ensure!(d.is_dir(), "--scene {}: not a folder", d.display());
    }
    if let Some(d) = &models {
        anyhow::ensure!(d.is_dir(), "--models {}: not a folder", d.display());
    }
    let models = models.or_else(|| {
        let d = crate::xfeat::weights::models_dir();
        d.is_dir().then_some(d)
    });
    match &models {
        Some(d) => println!("models {} under /models/", d.display()),
        None => println!(
            "no models folder: the page's learned matcher needs them; {}",
            crate::xfeat::WEIGHTS_HINT
        ),
    }
    crate::serve::serve(
        &app,
        scene.as_deref(),
        models.as_deref(),
        &host,
        port,
        Default::default(),
        |url| match &scene {
            Some(d) => println!(
                "uavloc web app at {url} (scene {} under /scene/)",
                d.display()
            ),
            None => {
                println!("uavloc web app at {url} (no scene folder: the demo button will say so)")
            }
        },
    )
    .map_err(anyhow::Error::msg)?;
    Ok(())
}
