//! The upload protocol end to end on loopback: the robot's client against an in-process dock.

mod common;

use common::*;
use dock::jobs::Registry;
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use robot::upload::Segment;
use shared::upload::{checksum_header, to_hex, CreateUpload, UploadStatus};

fn stored_bytes(dir: &std::path::Path, robot: &str, run: &str, seg: &str) -> Vec<u8> {
    std::fs::read(
        dir.join("segments")
            .join(robot)
            .join(run)
            .join(format!("{seg}.rlog")),
    )
    .unwrap()
}

#[test]
fn uploads_cut_at_random_offsets_resume_and_store_one_exact_copy() {
    let data = tempfile::tempdir().unwrap();
    let logs = tempfile::tempdir().unwrap();
    let token = add_robot(data.path(), "r1");
    let dock = TestDock::start(config(data.path()), Registry::new());
    let mut rng = SmallRng::seed_from_u64(11);
    let path = write_segment(logs.path(), "run-1", "seg-0", 3 << 20, 1);
    // Connections cut at random points of the request stream, mid-chunk and mid-header.
    // The client keeps connections alive, so each budget spans several chunks; together they
    // stay below the segment so that every cut happens.
    let cuts: Vec<usize> = (0..6).map(|_| rng.random_range(10..400_000)).collect();
    let proxy = CuttingProxy::start(dock.addr, cuts);
    let seg = Segment::describe(&path).unwrap();
    let mut offsets = Vec::new();
    let receipt = uploader(&proxy.url(), &token, 256 << 10)
        .upload_and_remove(&seg, false, &mut |p| offsets.push(p.offset))
        .unwrap();
    assert_eq!(proxy.cuts_left(), 0, "every cut was exercised");
    assert!(receipt.stored_durably);
    assert_eq!(receipt.sha256, seg.sha256);
    assert!(!path.exists(), "the local copy goes after the receipt");
    // Resumed passes start where the dock stood, never from zero again.
    assert!(offsets.windows(2).all(|w| w[1] >= w[0]), "{offsets:?}");
    let stored = stored_bytes(data.path(), "r1", "run-1", "seg-0");
    assert_eq!(to_hex(&sha256(&stored)), seg.sha256);
    dock.stop();
    assert_eq!(count(data.path(), "SELECT COUNT(*) FROM segments"), 1);
    assert_eq!(
        count(
            data.path(),
            "SELECT COUNT(*) FROM jobs WHERE kind = 'ingest'"
        ),
        1
    );
}

fn sha256(b: &[u8]) -> Vec<u8> {
    use sha2::Digest;
    sha2::Sha256::digest(b).to_vec()
}

#[test]
fn an_upload_resumes_across_a_dock_restart() {
    let data = tempfile::tempdir().unwrap();
    let logs = tempfile::tempdir().unwrap();
    let token = add_robot(data.path(), "r1");
    let path = write_segment(logs.path(), "run-2", "seg-0", 2 << 20, 2);
    let seg = Segment::describe(&path).unwrap();
    let dock = TestDock::start(config(data.path()), Registry::new());
    // Half the segment, then the connection dies and the client gives up.
    let proxy = CuttingProxy::start(dock.addr, vec![(1 << 20) + 5000; 3]);
    let mut c = robot::upload::UploaderConfig::new(&proxy.url(), &token);
    c.chunk_bytes = 128 << 10;
    c.retry.max_attempts = 1;
    let first = robot::upload::Uploader::new(c).upload(&seg, &mut |_| {});
    assert!(first.is_err());
    dock.stop();
    let held = count(data.path(), "SELECT offset FROM uploads");
    assert!((1..2 << 20).contains(&held), "held {held}");
    let dock = TestDock::start(config(data.path()), Registry::new());
    let mut first_offset = None;
    let receipt = uploader(&dock.url(), &token, 128 << 10)
        .upload(&seg, &mut |p| {
            first_offset.get_or_insert(p.offset);
        })
        .unwrap();
    assert_eq!(
        first_offset,
        Some(held as u64),
        "resumed at the stored offset"
    );
    assert_eq!(receipt.sha256, seg.sha256);
    assert_eq!(
        to_hex(&sha256(&stored_bytes(data.path(), "r1", "run-2", "seg-0"))),
        seg.sha256
    );
}

#[test]
fn the_same_segment_twice_is_one_copy_with_the_same_receipt() {
    let data = tempfile::tempdir().unwrap();
    let logs = tempfile::tempdir().unwrap();
    let token = add_robot(data.path(), "r1");
    let dock = TestDock::start(config(data.path()), Registry::new());
    let path = write_segment(logs.path(), "run-3", "seg-0", 300_000, 3);
    let seg = Segment::describe(&path).unwrap();
    let mut up = uploader(&dock.url(), &token, 64 << 10);
    let a = up.upload_and_remove(&seg, true, &mut |_| {}).unwrap();
    assert!(path.exists(), "--keep keeps the local copy");
    let mut chunks = 0;
    let b = up.upload(&seg, &mut |_| chunks += 1).unwrap();
    assert_eq!(a, b);
    assert_eq!(chunks, 0, "a complete upload sends nothing again");
    // Another content under the same segment id is refused, not mixed in.
    std::fs::write(&path, b"different").unwrap();
    let other = Segment::describe(&path).unwrap();
    assert!(up.upload(&other, &mut |_| {}).is_err());
    dock.stop();
    assert_eq!(count(data.path(), "SELECT COUNT(*) FROM segments"), 1);
    assert_eq!(count(data.path(), "SELECT COUNT(*) FROM jobs"), 1);
}

fn create(agent: &ureq::Agent, url: &str, token: &str, req: &CreateUpload) -> (u16, String) {
    let mut resp = agent
        .post(format!("{url}/api/v1/uploads"))
        .header("authorization", format!("Bearer {token}"))
        .content_type("application/json")
        .send(&serde_json::to_vec(req).unwrap()[..])
        .unwrap();
    (
        resp.status().as_u16(),
        resp.body_mut().read_to_string().unwrap(),
    )
}

fn patch(
    agent: &ureq::Agent,
    url: &str,
    token: &str,
    id: u64,
    offset: u64,
    checksum: &str,
    body: &[u8],
) -> u16 {
    agent
        .patch(format!("{url}/api/v1/uploads/{id}"))
        .header("authorization", format!("Bearer {token}"))
        .header("upload-offset", offset.to_string())
        .header("upload-checksum", checksum_header(checksum))
        .content_type("application/offset+octet-stream")
        .send(body)
        .unwrap()
        .status()
        .as_u16()
}

fn head_offset(agent: &ureq::Agent, url: &str, token: &str, id: u64) -> (u16, Option<u64>) {
    let resp = agent
        .head(format!("{url}/api/v1/uploads/{id}"))
        .header("authorization", format!("Bearer {token}"))
        .call()
        .unwrap();
    let off = resp
        .headers()
        .get("upload-offset")
        .and_then(|v| v.to_str().ok()?.parse().ok());
    (resp.status().as_u16(), off)
}

fn request(seg: &Segment) -> CreateUpload {
    CreateUpload {
        run_id: seg.run_id.clone(),
        segment_id: seg.segment_id.clone(),
        name: "x.rlog".into(),
        size: seg.size,
        sha256: seg.sha256.clone(),
    }
}

#[test]
fn a_corrupted_chunk_is_discarded_and_the_upload_continues() {
    let data = tempfile::tempdir().unwrap();
    let logs = tempfile::tempdir().unwrap();
    let token = add_robot(data.path(), "r1");
    let dock = TestDock::start(config(data.path()), Registry::new());
    let path = write_segment(logs.path(), "run-4", "seg-0", 200_000, 4);
    let seg = Segment::describe(&path).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let agent = agent();
    let (status, body) = create(&agent, &dock.url(), &token, &request(&seg));
    assert_eq!(status, 201, "{body}");
    let st: UploadStatus = serde_json::from_str(&body).unwrap();
    let good = &bytes[..50_000];
    assert_eq!(
        patch(
            &agent,
            &dock.url(),
            &token,
            st.upload_id,
            0,
            &to_hex(&sha256(good)),
            good
        ),
        204
    );
    // The chunk is flipped in transit: its checksum no longer matches.
    let mut bad = bytes[50_000..100_000].to_vec();
    bad[1234] ^= 0x40;
    let sum = to_hex(&sha256(&bytes[50_000..100_000]));
    assert_eq!(
        patch(
            &agent,
            &dock.url(),
            &token,
            st.upload_id,
            50_000,
            &sum,
            &bad
        ),
        460
    );
    assert_eq!(
        head_offset(&agent, &dock.url(), &token, st.upload_id),
        (200, Some(50_000))
    );
    // A chunk at a stale offset is refused with the dock's offset.
    assert_eq!(
        patch(
            &agent,
            &dock.url(),
            &token,
            st.upload_id,
            0,
            &to_hex(&sha256(good)),
            good
        ),
        409
    );
    let receipt = uploader(&dock.url(), &token, 64 << 10)
        .upload(&seg, &mut |_| {})
        .unwrap();
    assert_eq!(receipt.sha256, seg.sha256);
    assert_eq!(stored_bytes(data.path(), "r1", "run-4", "seg-0"), bytes);
}

#[test]
fn tokens_missing_wrong_or_of_another_robot_are_refused() {
    let data = tempfile::tempdir().unwrap();
    let logs = tempfile::tempdir().unwrap();
    let t1 = add_robot(data.path(), "r1");
    let t2 = add_robot(data.path(), "r2");
    let dock = TestDock::start(config(data.path()), Registry::new());
    let path = write_segment(logs.path(), "run-5", "seg-0", 10_000, 5);
    let seg = Segment::describe(&path).unwrap();
    let agent = agent();
    let req = request(&seg);
    let body = serde_json::to_vec(&req).unwrap();
    let no_token = agent
        .post(format!("{}/api/v1/uploads", dock.url()))
        .content_type("application/json")
        .send(&body[..])
        .unwrap();
    assert_eq!(no_token.status().as_u16(), 401);
    assert_eq!(create(&agent, &dock.url(), "dk1_0000", &req).0, 401);
    assert_eq!(create(&agent, &dock.url(), &format!("{t1}x"), &req).0, 401);
    let (status, body) = create(&agent, &dock.url(), &t1, &req);
    assert_eq!(status, 201);
    let st: UploadStatus = serde_json::from_str(&body).unwrap();
    // r2 cannot see or write r1's upload.
    assert_eq!(head_offset(&agent, &dock.url(), &t2, st.upload_id).0, 404);
    let bytes = std::fs::read(&path).unwrap();
    let sum = to_hex(&sha256(&bytes));
    assert_eq!(
        patch(&agent, &dock.url(), &t2, st.upload_id, 0, &sum, &bytes),
        404
    );
    assert_eq!(
        patch(&agent, &dock.url(), "nope", st.upload_id, 0, &sum, &bytes),
        401
    );
    assert_eq!(
        head_offset(&agent, &dock.url(), &t1, st.upload_id),
        (200, Some(0))
    );
    // The same run name from r2 is r2's own run.
    assert_eq!(create(&agent, &dock.url(), &t2, &req).0, 201);
    dock.stop();
    assert_eq!(count(data.path(), "SELECT COUNT(*) FROM runs"), 2);
    assert_eq!(
        count(data.path(), "SELECT COUNT(DISTINCT robot_id) FROM runs"),
        2
    );
}

#[test]
fn names_with_path_traversal_are_refused() {
    let data = tempfile::tempdir().unwrap();
    let token = add_robot(data.path(), "r1");
    let dock = TestDock::start(config(data.path()), Registry::new());
    let agent = agent();
    let good = CreateUpload {
        run_id: "run".into(),
        segment_id: "seg".into(),
        name: "../../etc/passwd".into(),
        size: 3,
        sha256: "a".repeat(64),
    };
    for (run, seg) in [
        ("..", "seg"),
        ("../x", "seg"),
        ("run", "../../x"),
        ("run", "a/b"),
        ("/abs", "s"),
        ("run", ".x"),
        ("r\\un", "s"),
    ] {
        let req = CreateUpload {
            run_id: run.into(),
            segment_id: seg.into(),
            ..good.clone()
        };
        let (status, body) = create(&agent, &dock.url(), &token, &req);
        assert_eq!(status, 400, "{run:?}/{seg:?}: {body}");
    }
    // The client's file name is informative only: the stored path uses validated ids.
    assert_eq!(create(&agent, &dock.url(), &token, &good).0, 201);
    let resp = agent
        .head(format!("{}/api/v1/uploads/..%2F..%2Fx", dock.url()))
        .header("authorization", format!("Bearer {token}"))
        .call()
        .unwrap();
    assert_eq!(resp.status().as_u16(), 400);
    dock.stop();
    let mut names: Vec<String> = std::fs::read_dir(data.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| !n.starts_with("dock.sqlite"))
        .collect();
    names.sort();
    assert!(names.is_empty() || names == ["segments"], "{names:?}");
}

#[test]
fn oversize_segments_and_chunks_are_refused() {
    let data = tempfile::tempdir().unwrap();
    let token = add_robot(data.path(), "r1");
    let mut cfg = config(data.path());
    cfg.limits.max_segment_bytes = 1 << 20;
    cfg.limits.max_chunk_bytes = 64 << 10;
    let dock = TestDock::start(cfg, Registry::new());
    let agent = agent();
    let req = CreateUpload {
        run_id: "run".into(),
        segment_id: "big".into(),
        name: "big.rlog".into(),
        size: (1 << 20) + 1,
        sha256: "a".repeat(64),
    };
    assert_eq!(create(&agent, &dock.url(), &token, &req).0, 413);
    let req = CreateUpload {
        segment_id: "small".into(),
        size: 100_000,
        ..req
    };
    let (status, body) = create(&agent, &dock.url(), &token, &req);
    assert_eq!(status, 201);
    let st: UploadStatus = serde_json::from_str(&body).unwrap();
    // Over the chunk limit, and past the segment's end.
    let big = vec![7u8; 80 << 10];
    assert_eq!(
        patch(
            &agent,
            &dock.url(),
            &token,
            st.upload_id,
            0,
            &to_hex(&sha256(&big)),
            &big
        ),
        413
    );
    let ok = vec![7u8; 60_000];
    assert_eq!(
        patch(
            &agent,
            &dock.url(),
            &token,
            st.upload_id,
            0,
            &to_hex(&sha256(&ok)),
            &ok
        ),
        204
    );
    assert_eq!(
        patch(
            &agent,
            &dock.url(),
            &token,
            st.upload_id,
            60_000,
            &to_hex(&sha256(&ok)),
            &ok
        ),
        413
    );
    assert_eq!(
        head_offset(&agent, &dock.url(), &token, st.upload_id),
        (200, Some(60_000))
    );
}

#[test]
fn several_robots_upload_at_once() {
    let data = tempfile::tempdir().unwrap();
    let logs = tempfile::tempdir().unwrap();
    let names = ["r1", "r2", "r3", "r4"];
    let tokens: Vec<String> = names.iter().map(|n| add_robot(data.path(), n)).collect();
    let dock = TestDock::start(config(data.path()), Registry::new());
    let url = dock.url();
    std::thread::scope(|s| {
        for (i, token) in tokens.iter().enumerate() {
            let (url, dir) = (url.clone(), logs.path().join(names[i]));
            s.spawn(move || {
                let mut up = uploader(&url, token, 64 << 10);
                for k in 0..3 {
                    let p = write_segment(
                        &dir,
                        "run-1",
                        &format!("seg-{k}"),
                        150_000 + k * 1000,
                        (i * 10 + k) as u64,
                    );
                    let seg = Segment::describe(&p).unwrap();
                    let r = up.upload_and_remove(&seg, false, &mut |_| {}).unwrap();
                    assert_eq!(r.sha256, seg.sha256);
                }
            });
        }
    });
    let agent = agent();
    let runs: Vec<dock::api::views::RunInfo> = serde_json::from_str(
        &agent
            .get(format!("{url}/api/v1/runs"))
            .call()
            .unwrap()
            .body_mut()
            .read_to_string()
            .unwrap(),
    )
    .unwrap();
    assert_eq!(runs.len(), 4);
    assert!(runs.iter().all(|r| r.segments == 3 && r.name == "run-1"));
    let jobs: Vec<dock::api::views::JobInfo> = serde_json::from_str(
        &agent
            .get(format!("{url}/api/v1/jobs?kind=ingest&state=pending"))
            .call()
            .unwrap()
            .body_mut()
            .read_to_string()
            .unwrap(),
    )
    .unwrap();
    assert_eq!(jobs.len(), 12);
    let robots = agent
        .get(format!("{url}/api/v1/robots"))
        .call()
        .unwrap()
        .body_mut()
        .read_to_string()
        .unwrap();
    assert!(
        robots.contains("\"r3\"") && !robots.contains("dk1_"),
        "{robots}"
    );
}

#[test]
fn the_openapi_description_lists_the_routes() {
    let data = tempfile::tempdir().unwrap();
    let dock = TestDock::start(config(data.path()), Registry::new());
    let text = agent()
        .get(format!("{}/api/v1/openapi.json", dock.url()))
        .call()
        .unwrap()
        .body_mut()
        .read_to_string()
        .unwrap();
    let doc: serde_json::Value = serde_json::from_str(&text).unwrap();
    let paths = doc["paths"].as_object().unwrap();
    for p in [
        "/api/v1/uploads",
        "/api/v1/uploads/{id}",
        "/api/v1/runs",
        "/api/v1/jobs",
        "/api/v1/robots",
        "/api/v1/segments",
        "/api/v1/runs/{id}/store_map.png",
        "/api/v1/frames/{id}/crop",
        "/api/v1/runs/{id}/changes",
        "/api/v1/runs/{id}/changes.csv",
    ] {
        assert!(paths.contains_key(p), "{p} missing");
    }
    let upload = &doc["paths"]["/api/v1/uploads/{id}"];
    assert!(upload["patch"].is_object() && upload["head"].is_object());
    assert!(doc["components"]["schemas"]["Receipt"].is_object());
}

#[test]
fn a_segment_file_that_lost_bytes_resumes_from_what_it_still_holds() {
    let data = tempfile::tempdir().unwrap();
    let logs = tempfile::tempdir().unwrap();
    let token = add_robot(data.path(), "r1");
    let dock = TestDock::start(config(data.path()), Registry::new());
    let path = write_segment(logs.path(), "run-6", "seg-0", 150_000, 6);
    let seg = Segment::describe(&path).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let agent = agent();
    let (_, body) = create(&agent, &dock.url(), &token, &request(&seg));
    let st: UploadStatus = serde_json::from_str(&body).unwrap();
    for at in [0usize, 50_000] {
        let c = &bytes[at..at + 50_000];
        let s = patch(
            &agent,
            &dock.url(),
            &token,
            st.upload_id,
            at as u64,
            &to_hex(&sha256(c)),
            c,
        );
        assert_eq!(s, 204);
    }
    // As after a power loss: the file lost its unsynced tail.
    let stored = data.path().join("segments/r1/run-6/seg-0.rlog");
    std::fs::OpenOptions::new()
        .write(true)
        .open(&stored)
        .unwrap()
        .set_len(70_000)
        .unwrap();
    let c = &bytes[100_000..150_000];
    let s = patch(
        &agent,
        &dock.url(),
        &token,
        st.upload_id,
        100_000,
        &to_hex(&sha256(c)),
        c,
    );
    assert_eq!(s, 409);
    assert_eq!(
        head_offset(&agent, &dock.url(), &token, st.upload_id),
        (200, Some(70_000))
    );
    let receipt = uploader(&dock.url(), &token, 64 << 10)
        .upload(&seg, &mut |_| {})
        .unwrap();
    assert_eq!(receipt.sha256, seg.sha256);
    assert_eq!(std::fs::read(&stored).unwrap(), bytes);
}
