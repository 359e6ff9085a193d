#[path = "../benches/cpu_substep.rs"]
#[allow(dead_code)]
mod bench;
use softsub::cpu_solver::CpuSolver;
use softsub::solver::{Solver, SolverOptions};
use softsub::world::{World, WorldOptions};
fn main() {
    let world = World::from_scene(bench::block_scene(100_000), WorldOptions::default()).unwrap();
    let mut s = CpuSolver::<f32>::new(world.clone(), SolverOptions::default());
    s.substep().unwrap();
    let t = std::time::Instant::now();
    s.sort();
    println!("sort {:?}", t.elapsed());
    let t = std::time::Instant::now();
    s.compute_forces();
    println!("forces {:?}", t.elapsed());
    let t = std::time::Instant::now();
    s.integrate();
    println!("integrate {:?}", t.elapsed());
    let (pos, _, _, starts) = s.sorted_state();
    let g = world.grid;
    let mut cand = 0usize;
    let mut maxb = 0;
    for w in starts.windows(2) {
        maxb = maxb.max(w[1] - w[0]);
    }
    for i in (0..pos.len()).step_by(97) {
        let c = g.cell_of(pos[i]);
        for off in softsub::grid::NEIGHBOUR_OFFSETS.iter() {
            let b = g.bucket_of_cell([c[0] + off[0], c[1] + off[1], c[2] + off[2]]) as usize;
            cand += (starts[b + 1] - starts[b]) as usize;
        }
    }
    println!(
        "cell {} buckets {} max bucket {} candidates/particle {}",
        g.cell_size(),
        g.bucket_count,
        maxb,
        cand as f64 / (pos.len() / 97) as f64
    );
}
