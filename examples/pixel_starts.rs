//! Prints the seeded starts of the pixel-mode sweep (`scripts/pixel_sweep`), one per line:
//! scenario, seed, "x,z,heading_deg". auto-epipolar: paper 001's ±30° and ±20° trials for
//! seeds 1–8 (the scene is seeded); nonholonomic-epipole: the paper-000 default start for
//! seed 1 and `nonholonomic_seeded_start` for seeds 2–12.

use episervo::sim::pixel_scenarios::nonholonomic_seeded_start;
use episervo::sim::scenario::auto_epipolar_trial_start;

fn main() -> episervo::Result<()> {
    for seed in 1..=8u64 {
        for yaw in [30.0, -30.0, 20.0, -20.0] {
            let p = auto_epipolar_trial_start(yaw);
            println!("auto-epipolar {seed} {:.4},{:.4},{yaw}", p.x_m, p.z_m);
        }
    }
    println!("nonholonomic-epipole 1 2,-3.5,20");
    for seed in 2..=12u64 {
        let p = nonholonomic_seeded_start(seed, 320, 240)?;
        println!(
            "nonholonomic-epipole {seed} {:.4},{:.4},{:.3}",
            p.x_m,
            p.z_m,
            p.heading_rad.to_degrees()
        );
    }
    Ok(())
}
