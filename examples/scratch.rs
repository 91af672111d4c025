use vdpg::*;
fn main() {
    let f = cases::mbb(0.5).unwrap();
    for order in [
        SeedOrder::OpenList,
        SeedOrder::NewestFirst,
        SeedOrder::PathQueue,
    ] {
        let mut c = PlanConfig::default();
        c.seed_order = order;
        let p = PlanParams::new(c).unwrap();
        let t = std::time::Instant::now();
        let plan = plan::plan(&f, &p);
        let len: f64 = plan
            .paths
            .iter()
            .map(|l| geometry::polyline_length(l))
            .sum();
        println!(
            "{order:?}: {} paths, {:.0} mm, {} pts, {:?}, {:?}",
            plan.paths.len(),
            len,
            plan.path_points(),
            t.elapsed(),
            plan.stats
        );
        if order == SeedOrder::NewestFirst {
            let svg = preview::svg(&f, &plan.paths, &preview::PreviewOptions::default());
            std::fs::write("/tmp/mbb-plan.svg", svg).unwrap();
        }
    }
}
