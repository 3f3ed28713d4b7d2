//! `dock library build`.

use anyhow::Context;
use std::path::PathBuf;
use vision::library::{BuildParams, Library};

#[derive(clap::Subcommand)]
pub enum LibraryCommand {
    /// Describe every template of a catalog (catalog.json or its folder) or of a folder tree
    /// DIR/<department>/<product>/<images> and write the library file.
    Build {
        source: PathBuf,
        #[arg(long)]
        out: PathBuf,
        /// Upper bound on descriptors per product.
        #[arg(long, default_value_t = BuildParams::default().max_per_product)]
        max_per_product: usize,
        /// Seed of the per-product descriptor selection.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
}

pub fn run(command: LibraryCommand) -> anyhow::Result<()> {
    match command {
        LibraryCommand::Build {
            source,
            out,
            max_per_product,
            seed,
        } => {
            let params = BuildParams {
                max_per_product,
                seed,
                ..BuildParams::default()
            };
            let lib = Library::build(&source, &params)
                .with_context(|| format!("building a library from {}", source.display()))?;
            lib.save(&out)?;
            println!(
                "{}: {} products, {} templates, {} descriptors",
                out.display(),
                lib.products.len(),
                lib.templates.len(),
                lib.len()
            );
            Ok(())
        }
    }
}
