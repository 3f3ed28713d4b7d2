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
        /// Lists of the inverted file the approximate matcher scans (0 = about the square root
        /// of the descriptor count).
        #[arg(long, default_value_t = 0)]
        ivf_lists: usize,
    },
}

pub fn run(command: LibraryCommand) -> anyhow::Result<()> {
    match command {
        LibraryCommand::Build {
            source,
            out,
            max_per_product,
            seed,
            ivf_lists,
        } => {
            let params = BuildParams {
                max_per_product,
                seed,
                ivf_lists,
                ..BuildParams::default()
            };
            let lib = Library::build(&source, &params)
                .with_context(|| format!("building a library from {}", source.display()))?;
            lib.save(&out)?;
            println!(
                "{}: {} products, {} templates, {} descriptors, {} IVF lists",
                out.display(),
                lib.products.len(),
                lib.templates.len(),
                lib.len(),
                lib.ivf().n_lists()
            );
            Ok(())
        }
    }
}
