//! `robot upload --dock URL --token TOKEN LOG…`: sends finished segments to the dock through the
//! same client the robot uses after a tour, printing progress and each receipt.

use std::io::Write;
use std::path::PathBuf;

use crate::upload::{find_segments, Segment, Uploader, UploaderConfig};

/// Command-line arguments.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Base URL of the dock, e.g. http://dock.local:8470.
    #[arg(long)]
    pub dock: String,
    /// This robot's token (from `dock robot add`).
    #[arg(long)]
    pub token: String,
    /// Keep local segments after the dock's receipt.
    #[arg(long)]
    pub keep: bool,
    /// Chunk size in KiB.
    #[arg(long, default_value_t = 1024)]
    pub chunk_kib: usize,
    /// Segment files (*.rlog) or run directories.
    #[arg(required = true)]
    pub logs: Vec<PathBuf>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let paths = find_segments(&a.logs)?;
    if paths.is_empty() {
        anyhow::bail!("no segments (*.rlog) under the given paths");
    }
    let mut config = UploaderConfig::new(&a.dock, &a.token);
    config.chunk_bytes = a.chunk_kib.max(1) * 1024;
    let mut uploader = Uploader::new(config);
    let mut failed = 0;
    for path in &paths {
        let segment = Segment::describe(path)?;
        let label = format!("{}/{}", segment.run_id, segment.segment_id);
        let mut last_pct = None;
        let result = uploader.upload_and_remove(&segment, a.keep, &mut |p| {
            let pct = (p.offset * 100).checked_div(p.size).unwrap_or(100);
            if last_pct != Some(pct) {
                last_pct = Some(pct);
                eprint!("\r{label}: {pct:3}% of {} bytes", p.size);
                let _ = std::io::stderr().flush();
            }
        });
        eprintln!();
        match result {
            Ok(r) => println!(
                "{label}: stored durably={} size={} sha256={} at {} ms{}",
                r.stored_durably,
                r.size,
                r.sha256,
                r.stored_at_ms,
                if a.keep {
                    " (kept)"
                } else {
                    " (local copy deleted)"
                }
            ),
            Err(e) => {
                failed += 1;
                eprintln!("{label}: {e}; the segment stays for the next attempt");
            }
        }
    }
    if failed > 0 {
        anyhow::bail!("{failed} of {} segments not uploaded", paths.len());
    }
    Ok(())
}
