use hil_sim::world::people::{Crowd, CrowdParams};
use shared::geometry::Point2;
fn main() {
    let map = shared::map_io::load_ros_map(std::path::Path::new("/tmp/r/store/store.yaml")).unwrap();
    let mut c = Crowd::new(&map.grid, CrowdParams { people: 3, seed: 7 ^ 0x9e37_79b9, ..CrowdParams::default() }, Point2::new(10.45, 1.7)).unwrap();
    let mut last: Vec<Point2> = c.people().iter().map(|p| p.position).collect();
    for k in 0..20000 {
        c.step(0.005, Point2::new(10.45, 1.7), 0.25, Point2::new(0.0, 0.0));
        for (i, p) in c.people().iter().enumerate() {
            let d = p.position.dist(last[i]);
            if d > 0.02 { println!("step {k} person {i} jumped {d:.3} from {:?} to {:?}", last[i], p.position); }
            last[i] = p.position;
        }
    }
}
