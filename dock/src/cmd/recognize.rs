//! `dock recognize`: the product whose heatmap peaks highest in each photo.

use anyhow::Context;
use std::io::Write;
use std::path::PathBuf;
use vision::library::Library;
use vision::recognize::{classify_image, Matcher, Params};

#[derive(clap::Args)]
pub struct RecognizeArgs {
    #[arg(long)]
    library: PathBuf,
    /// One JSON object per image: image, product, department, score.
    #[arg(long)]
    json: bool,
    /// Descriptor matching: `exact` (every descriptor of every product, the reference) or
    /// `ivf` / `ivf:PROBES` (the library's inverted file, scanning PROBES lists; the default).
    #[arg(long, default_value_t = Matcher::default())]
    matcher: Matcher,
    #[arg(required = true)]
    images: Vec<PathBuf>,
}

pub fn run(args: RecognizeArgs) -> anyhow::Result<()> {
    let lib = Library::load(&args.library)
        .with_context(|| format!("loading the library {}", args.library.display()))?;
    let params = Params {
        matcher: args.matcher,
        ..Params::default()
    };
    let mut out = std::io::stdout().lock();
    for path in &args.images {
        let img = image::open(path)
            .with_context(|| format!("reading {}", path.display()))?
            .to_luma8();
        let best = classify_image(&lib, &img, &params)
            .with_context(|| format!("recognising {}", path.display()))?;
        let product = best.and_then(|(c, s)| lib.products.get(c as usize).map(|p| (p, s)));
        let name = product.map(|(p, _)| p.name.as_str());
        let department = product.and_then(|(p, _)| p.departments.first().map(String::as_str));
        let score = product.map(|(_, s)| s);
        if args.json {
            let line = serde_json::json!({
                "image": path.display().to_string(),
                "product": name,
                "department": department,
                "score": score,
            });
            writeln!(out, "{line}")?;
        } else {
            match (name, department, score) {
                (Some(n), Some(d), Some(s)) => {
                    writeln!(out, "{}: {n} ({d}) {s:.3}", path.display())?
                }
                (Some(n), None, Some(s)) => writeln!(out, "{}: {n} {s:.3}", path.display())?,
                _ => writeln!(out, "{}: nothing recognised", path.display())?,
            }
        }
    }
    Ok(())
}
