//! `dock library build`.

use anyhow::Context;
use std::path::PathBuf;
use vision::calibrate::CalibrationParams;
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
        /// Null scenes the per-product calibration reads (0: no calibration).
        #[arg(long, default_value_t = CalibrationParams::default().scenes)]
        calibration_scenes: usize,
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
            calibration_scenes,
        } => {
            let params = BuildParams {
                max_per_product,
                seed,
                ivf_lists,
                calibration: CalibrationParams {
                    scenes: calibration_scenes,
                    ..CalibrationParams::default()
                },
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
            print!("{}", discount_report(&lib));
            Ok(())
        }
    }
}

/// The products calibration discounted, most first, with their null response against the
/// library's median.
fn discount_report(lib: &Library) -> String {
    let c = &lib.calibration;
    let d = c.discounted();
    let mut out = format!(
        "calibration: median null response {:.1} mean votes; {} of {} products discounted\n",
        c.reference,
        d.len(),
        lib.products.len()
    );
    for (p, w) in d {
        let null = c.null_response[p].unwrap_or(0.0);
        out += &format!(
            "  {:>5.1} % of its votes  {} {} (null response {null:.1})\n",
            100.0 * w,
            lib.products[p].upc,
            lib.products[p].name
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use vision::calibrate::Calibration;
    use vision::library::{LibraryProduct, Parts};

    #[test]
    fn the_report_lists_discounted_products_most_first() {
        let product = |i: usize| LibraryProduct {
            upc: format!("{i:012}"),
            name: format!("Product {i}"),
            size_m: None,
            departments: vec!["d".into()],
        };
        let mut lib = Library::from_parts(Parts {
            products: (0..3).map(product).collect(),
            templates: vec![],
            dim: 2,
            descriptors: vec![],
            template_of: vec![],
            x: vec![],
            y: vec![],
            scale: vec![],
            colour: vec![],
        })
        .unwrap();
        lib.calibration = Calibration {
            null_response: vec![Some(10.0), Some(40.0), Some(20.0)],
            reference: 20.0,
            vote_weight: vec![1.0, 0.5, 1.0],
        };
        let text = discount_report(&lib);
        assert!(text.contains("1 of 3 products discounted"), "{text}");
        assert!(
            text.contains("50.0 % of its votes  000000000001 Product 1 (null response 40.0)"),
            "{text}"
        );
        assert!(!text.contains("Product 0"), "{text}");
    }
}
