//! Dense SIFT throughput (descriptors/s) side by side with VLFeat's `vl_dsift` in fast mode and
//! OpenCV's SIFT `compute()` at the same grid keypoints, on one deterministic textured image per
//! size, step 5, bin sizes 4 and 8, 1 and 2 threads. Peers that are not installed are skipped;
//! `benches/peers/setup.sh` installs them. `DSIFT_REPS` sets the repetitions (median is kept).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use vision::dsift::{dense_sift, DsiftParams, ImageView};

const SIZES: [(usize, usize); 2] = [(1280, 1024), (640, 480)];
const BINS: [usize; 2] = [4, 8];
const THREADS: [usize; 2] = [1, 2];
const STEP: usize = 5;

/// Sinusoid texture plus hash noise: gradients of every orientation, no file needed.
fn textured(w: usize, h: usize) -> Vec<u8> {
    (0..w * h)
        .map(|i| {
            let (x, y) = ((i % w) as f32, (i / w) as f32);
            let mut z = (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
            z ^= z >> 29;
            let noise = (z % 41) as f32 - 20.0;
            let v = 128.0
                + 50.0 * (0.11 * x + 0.07 * y).sin()
                + 30.0 * (0.023 * x - 0.19 * y).sin()
                + noise;
            v.clamp(0.0, 255.0) as u8
        })
        .collect()
}

fn write_pgm(path: &Path, w: usize, h: usize, pixels: &[u8]) -> std::io::Result<()> {
    let mut bytes = format!("P5\n{w} {h}\n255\n").into_bytes();
    bytes.extend_from_slice(pixels);
    std::fs::write(path, bytes)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Our extraction: (descriptors, median seconds).
fn ours(
    img: ImageView<'_>,
    bin: usize,
    threads: usize,
    reps: usize,
) -> Result<(usize, f64), String> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| e.to_string())?;
    let p = DsiftParams {
        bin_size: bin,
        step: STEP,
        ..DsiftParams::default()
    };
    pool.install(|| {
        let mut times = Vec::new();
        let mut n = 0;
        for _ in 0..reps {
            let t = Instant::now();
            let d = dense_sift(img, &p).map_err(|e| e.to_string())?;
            times.push(t.elapsed().as_secs_f64());
            n = d.len();
        }
        Ok((n, median(times)))
    })
}

/// Parses a peer's "<descriptors> <seconds>" line.
fn run_peer(cmd: &mut Command) -> Result<(usize, f64), String> {
    let out = cmd.output().map_err(|e| e.to_string())?;
    if !out.status.success() {
        return Err(String::from_utf8_lossy(&out.stderr).trim().to_string());
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let mut it = text.split_whitespace();
    let n = it.next().and_then(|s| s.parse().ok());
    let t = it.next().and_then(|s| s.parse().ok());
    match (n, t) {
        (Some(n), Some(t)) => Ok((n, t)),
        _ => Err(format!("unexpected peer output {text:?}")),
    }
}

/// Compiles the VLFeat harness, or says why it cannot.
fn vlfeat_harness(peers: &Path, out_dir: &Path) -> Result<PathBuf, String> {
    if !Path::new("/usr/include/vl/dsift.h").exists() {
        return Err(
            "VLFeat not installed (no /usr/include/vl/dsift.h; run benches/peers/setup.sh)".into(),
        );
    }
    let exe = out_dir.join("vlfeat_dsift");
    let status = Command::new("cc")
        .args(["-O2", "-o"])
        .arg(&exe)
        .arg(peers.join("vlfeat_dsift.c"))
        .arg("-lvl")
        .status()
        .map_err(|e| format!("no C compiler `cc`: {e}"))?;
    if !status.success() {
        return Err("compiling benches/peers/vlfeat_dsift.c failed".into());
    }
    Ok(exe)
}

/// The venv's Python if it has OpenCV, or says why not.
fn opencv_python(manifest: &Path) -> Result<PathBuf, String> {
    let python = std::env::var_os("DSIFT_PEERS_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| manifest.join("../../target/dsift-peers/bin/python3"));
    let ok = Command::new(&python)
        .args(["-c", "import cv2"])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false);
    if ok {
        Ok(python)
    } else {
        Err(format!(
            "OpenCV not installed ({} cannot import cv2; run benches/peers/setup.sh)",
            python.display()
        ))
    }
}

fn rate((n, secs): (usize, f64)) -> f64 {
    n as f64 / secs
}

fn main() -> Result<(), String> {
    let reps: usize = std::env::var("DSIFT_REPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(5)
        .max(1);
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    let peers = manifest.join("benches/peers");
    let out_dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("dsift-bench");
    std::fs::create_dir_all(&out_dir).map_err(|e| e.to_string())?;

    let vlfeat = vlfeat_harness(&peers, &out_dir);
    let opencv = opencv_python(manifest);
    for (name, peer) in [
        ("VLFeat", vlfeat.as_ref().err()),
        ("OpenCV", opencv.as_ref().err()),
    ] {
        if let Some(why) = peer {
            println!("skipping {name}: {why}");
        }
    }
    println!("dense SIFT, step {STEP}, median of {reps} runs; descriptors/s (descriptor count)");
    println!(
        "{:<10} {:>3} {:>3} | {:>18} | {:>18} {:>6} | {:>18} {:>6}",
        "image", "bin", "thr", "ours", "VLFeat fast (1 thr)", "ratio", "OpenCV SIFT", "ratio"
    );
    for (w, h) in SIZES {
        let bytes = textured(w, h);
        let pgm = out_dir.join(format!("textured_{w}x{h}.pgm"));
        write_pgm(&pgm, w, h, &bytes).map_err(|e| e.to_string())?;
        let pixels: Vec<f32> = bytes.iter().map(|&v| f32::from(v) / 255.0).collect();
        let img = ImageView::new(w, h, &pixels).map_err(|e| e.to_string())?;
        for bin in BINS {
            // VLFeat has no threading: one figure, compared with ours at each thread count.
            let vl = vlfeat.as_ref().ok().map(|exe| {
                run_peer(Command::new(exe).arg(&pgm).args([
                    bin.to_string(),
                    STEP.to_string(),
                    reps.to_string(),
                ]))
            });
            for threads in THREADS {
                let mine = ours(img, bin, threads, reps)?;
                let cv = opencv.as_ref().ok().map(|py| {
                    run_peer(
                        Command::new(py)
                            .arg(peers.join("opencv_sift.py"))
                            .arg(&pgm)
                            .args([
                                bin.to_string(),
                                STEP.to_string(),
                                reps.to_string(),
                                threads.to_string(),
                            ]),
                    )
                });
                let peer_cols = |r: &Option<Result<(usize, f64), String>>| match r {
                    Some(Ok(p)) => format!(
                        "{:>9.0} ({:>6}) {:>6.2}",
                        rate(*p),
                        p.0,
                        rate(mine) / rate(*p)
                    ),
                    Some(Err(e)) => format!("{:>25}", format!("failed: {e}")),
                    None => format!("{:>25}", "skipped"),
                };
                println!(
                    "{:<10} {:>3} {:>3} | {:>9.0} ({:>6}) | {} | {}",
                    format!("{w}x{h}"),
                    bin,
                    threads,
                    rate(mine),
                    mine.0,
                    peer_cols(&vl),
                    peer_cols(&cv)
                );
            }
        }
    }
    Ok(())
}
