use hil_sim::run::*;
fn main() {
    let cfg = RunConfig { map: "/tmp/r/store/store.yaml".into(), tour: Some("/tmp/r/run1/plan/tour.json".into()), seed: 7, people: 3, boxes: 2, transport: Transport::Inproc, out: "/tmp/r/x".into(), carmen: None, max_duration_s: None, speed_mps: 0.5, robot_bin: None, control: None };
    let (grid, tour) = map_and_tour(&cfg).unwrap();
    let (world, _, start) = build_world(&cfg, &grid, &tour).unwrap();
    println!("start {start:?}");
    for b in world.boxes() { println!("{b:?}"); }
}
