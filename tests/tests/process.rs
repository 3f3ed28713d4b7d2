//! The dock processes a simulated run end to end: a corner shop planned and stocked with the
//! model catalog, `hil-sim run` with the camera renders real frames into the run log, the
//! robot's uploader sends it to an in-process dock with the store's profile, and the dock
//! ingests, recognises, maps and evaluates it.

use std::path::Path;
use std::time::{Duration, Instant};

use dock::server::{self, ServeConfig};
use dock::store::{add_store, StoreSource};
use hil_sim::catalog::{generate as make_catalog, write, Preset};
use hil_sim::run::{run, CameraConfig, RunConfig, Transport};
use hil_sim::stock::{photographed_sides, save_stocking, stock, StockParams};
use robot::plan::planner::PlanParams;
use robot::plan::shelves::extract_shelves;
use robot::synth::{generate, SynthParams};

/// Simulated seconds of the tour, and the camera rate: about a dozen frames.
const DURATION_S: f64 = 24.0;
const RATE_HZ: f64 = 0.5;

fn get_json(agent: &ureq::Agent, url: &str) -> serde_json::Value {
    let mut resp = agent.get(url).call().unwrap();
    serde_json::from_str(&resp.body_mut().read_to_string().unwrap()).unwrap()
}

/// The corner shop, its model catalog and stocking, and a camera run of it under `dir/sim`.
fn simulate(dir: &Path) -> RunConfig {
    let store = generate(&SynthParams::corner_shop()).unwrap();
    let map = shared::map_io::save_ros_map(&store.grid, dir, "store").unwrap();
    let catalog_dir = dir.join("catalog");
    let g = make_catalog(&Preset::Model.params(4)).unwrap();
    write(&g, &catalog_dir).unwrap();
    let shelves = extract_shelves(&store.grid, &PlanParams::default().shelves);
    let tour = hil_sim::run::plan(&store.grid, &map).unwrap();
    let sides = photographed_sides(&tour, &shelves).unwrap();
    let name = map.file_name().unwrap().to_string_lossy().into_owned();
    let stocking = stock(&name, &shelves, &sides, &g.catalog, &StockParams::default()).unwrap();
    save_stocking(&stocking, &dir.join("stock.json")).unwrap();
    let cfg = RunConfig {
        slip: Default::default(),
        map,
        tour: None,
        seed: 9,
        people: 0,
        boxes: 0,
        transport: Transport::Inproc,
        out: dir.join("sim"),
        carmen: None,
        max_duration_s: Some(DURATION_S),
        speed_mps: 0.5,
        robot_bin: None,
        control: None,
        camera: Some(CameraConfig {
            stock: dir.join("stock.json"),
            catalog: catalog_dir,
            width: 640,
            height: 480,
            rate_hz: RATE_HZ,
            pitch_rad: 0.0,
        }),
    };
    run(&cfg).unwrap();
    cfg
}

#[test]
fn a_simulated_run_goes_from_receiving_to_processed_and_evaluates() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = simulate(dir.path());
    let data = dir.path().join("dock");
    std::fs::create_dir_all(&data).unwrap();
    let conn = dock::db::open(&server::db_path(&data)).unwrap();
    let token = dock::auth::add_robot(&conn, "sim").unwrap();
    // hil-sim's header names the store after the map's file stem.
    add_store(
        &conn,
        &data,
        "store",
        &StoreSource {
            map: &cfg.map,
            plan: &cfg.out.join("plan"),
            catalog: &dir.path().join("catalog"),
            library: None,
        },
    )
    .unwrap();

    let mut config = ServeConfig::new(&data);
    config.pool.workers = 2;
    config.pool.poll = Duration::from_millis(20);
    config.shutdown_deadline = Duration::from_secs(5);
    let registry = server::processing_registry(&data, 3);
    let (addr_tx, addr_rx) = std::sync::mpsc::channel();
    let (stop, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let thread = std::thread::spawn(move || {
        let rt = tokio::runtime::Runtime::new().unwrap();
        rt.block_on(async move {
            let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
            addr_tx.send(listener.local_addr().unwrap()).unwrap();
            server::serve(listener, config, registry, async {
                let _ = stop_rx.await;
            })
            .await
            .unwrap();
        });
    });
    let url = format!("http://{}", addr_rx.recv().unwrap());
    let agent: ureq::Agent = ureq::Agent::config_builder()
        .http_status_as_error(false)
        .build()
        .new_agent();

    let started = Instant::now();
    let paths = robot::upload::find_segments(&[cfg.out.join("log")]).unwrap();
    assert!(!paths.is_empty());
    let mut up = robot::upload::Uploader::new(robot::upload::UploaderConfig::new(&url, &token));
    let mut statuses = Vec::new();
    for p in &paths {
        up.upload(&robot::upload::Segment::describe(p).unwrap(), &mut |_| {})
            .unwrap();
        let runs = get_json(&agent, &format!("{url}/api/v1/runs"));
        statuses.push(runs[0]["status"].as_str().unwrap_or_default().to_string());
    }
    let end = Instant::now() + Duration::from_secs(120);
    let run = loop {
        let runs = get_json(&agent, &format!("{url}/api/v1/runs"));
        assert_eq!(runs.as_array().map(Vec::len), Some(1), "{runs}");
        let s = runs[0]["status"].as_str().unwrap_or_default().to_string();
        if statuses.last() != Some(&s) {
            statuses.push(s.clone());
        }
        if s == "processed" || s == "failed" || Instant::now() > end {
            break runs[0].clone();
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    let processing_s = started.elapsed().as_secs_f64();
    assert_eq!(run["status"], "processed", "{run}");
    assert_eq!(run["store"], "store");
    assert_eq!(run["name"], "sim-seed9");
    // The run was seen receiving or processing before it was processed, never failed.
    assert!(
        statuses
            .iter()
            .any(|s| s == "receiving" || s == "processing"),
        "{statuses:?}"
    );
    assert!(!statuses.iter().any(|s| s == "failed"), "{statuses:?}");
    let id = run["id"].as_i64().unwrap();
    let frames = dock_count(&data, "SELECT COUNT(*) FROM frames WHERE flag = 'ok'");
    let recognize_ms = dock_count(
        &data,
        "SELECT AVG(finished_ms - created_ms) FROM jobs WHERE kind = 'recognize'",
    );
    eprintln!(
        "{frames} usable frames processed in {processing_s:.1} s after upload start \
         (mean recognize job latency {recognize_ms} ms); statuses {statuses:?}"
    );

    // The semantic map: sections on every side that has placed detections, evidence frames
    // that exist.
    let map: semantic::SemanticMap = serde_json::from_value(get_json(
        &agent,
        &format!("{url}/api/v1/runs/{id}/semantic"),
    ))
    .unwrap();
    assert!(!map.objects.is_empty(), "nothing recognised");
    let seen: std::collections::BTreeSet<(i64, i64)> = {
        let mut st = conn
            .prepare("SELECT DISTINCT shelf, side FROM detections WHERE run_id = ?1 AND shelf IS NOT NULL")
            .unwrap();
        st.query_map([id], |r| Ok((r.get(0)?, r.get(1)?)))
            .unwrap()
            .collect::<Result<_, _>>()
            .unwrap()
    };
    for (shelf, side) in &seen {
        let covered: f64 = map
            .sections
            .iter()
            .filter(|s| s.shelf as i64 == *shelf && s.side as i64 == *side)
            .map(|s| s.length_m())
            .sum();
        let length = map
            .sides
            .iter()
            .find(|s| s.shelf as i64 == *shelf && s.side as i64 == *side)
            .map(|s| s.length_m())
            .unwrap();
        assert!(
            (covered - length).abs() < 1e-6,
            "side {shelf}/{side}: {covered} of {length} m"
        );
    }
    for o in &map.objects {
        assert!(!o.evidence.is_empty());
        for e in &o.evidence {
            assert_eq!(
                dock_count(
                    &data,
                    &format!("SELECT COUNT(*) FROM frames WHERE id = {}", e.frame_id)
                ),
                1
            );
        }
    }
    let csv = agent
        .get(&format!("{url}/api/v1/runs/{id}/sections.csv"))
        .call()
        .unwrap()
        .body_mut()
        .read_to_string()
        .unwrap();
    assert_eq!(csv.lines().count(), map.sections.len() + 1);
    assert_eq!(
        dock_count(
            &data,
            &format!("SELECT COUNT(*) FROM sections WHERE run_id = {id}")
        ) as usize,
        map.sections.len()
    );
    let png = agent
        .get(&format!("{url}/api/v1/runs/{id}/semantic_map.png"))
        .call()
        .unwrap()
        .body_mut()
        .read_to_vec()
        .unwrap();
    assert!(png.starts_with(b"\x89PNG"));

    // Re-running the semantic job writes the same result.
    let before =
        std::fs::read(dock::jobs::semantic::run_dir(&data, id).join("semantic.json")).unwrap();
    conn.execute(
        "UPDATE jobs SET state = 'pending', run_after_ms = 0, attempts = 0 WHERE kind = 'semantic'",
        [],
    )
    .unwrap();
    let end = Instant::now() + Duration::from_secs(30);
    while dock_count(
        &data,
        "SELECT COUNT(*) FROM jobs WHERE kind = 'semantic' AND state = 'done'",
    ) == 0
    {
        assert!(Instant::now() < end, "the semantic job did not re-run");
        std::thread::sleep(Duration::from_millis(50));
    }
    let after =
        std::fs::read(dock::jobs::semantic::run_dir(&data, id).join("semantic.json")).unwrap();
    assert_eq!(before, after, "the re-run wrote another result");
    let _ = stop.send(());
    thread.join().unwrap();

    // What `dock eval --data DIR --run ID` evaluates: the run's result, found by id and name.
    let result = dock::jobs::semantic::result_of_run(&data, &id.to_string()).unwrap();
    assert_eq!(
        dock::jobs::semantic::result_of_run(&data, "sim-seed9").unwrap(),
        result
    );
    let truth: shared::stock::Stocking =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("stock.json")).unwrap())
            .unwrap();
    let e = semantic::evaluate(&semantic::SemanticMap::load(&result).unwrap(), &truth).unwrap();
    eprintln!("{}", e.table());
    for v in [e.overall_department_error, e.precision, e.recall] {
        assert!((0.0..=1.0).contains(&v), "{v}");
    }
}

fn dock_count(data: &Path, sql: &str) -> i64 {
    let conn = dock::db::open(&server::db_path(data)).unwrap();
    conn.query_row(sql, [], |r| r.get::<_, Option<f64>>(0))
        .unwrap()
        .map_or(0, |v| v as i64)
}
