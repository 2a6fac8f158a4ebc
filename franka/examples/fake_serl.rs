//! A fake SERL robot server to try `--backend franka` without a robot: prints its URL, serves
//! until killed, and at exit writes every pose target it received to the file given, one JSON
//! array per line (`cargo run -p tether-franka --example fake_serl -- [POSES_OUT]`).

use std::io::Write;

use tether_franka::fake::FakeSerl;
use tether_franka::frame::TaskFrame;
use tether_skill_api::Pose;

fn main() -> std::io::Result<()> {
    let out = std::env::args().nth(1);
    let fake =
        FakeSerl::start(TaskFrame::default().to_base(&Pose::from_xyz_yaw(0.0, 0.0, 0.15, 0.0)))?;
    println!("{}", fake.url());
    std::io::stdout().flush()?;
    // Serves until stdin closes (or the process is killed).
    let mut sink = String::new();
    while std::io::stdin().read_line(&mut sink)? > 0 {}
    if let Some(path) = out {
        let mut f = std::fs::File::create(path)?;
        for c in fake.calls() {
            if let Some(p) = c.pose {
                writeln!(f, "{}", serde_json::to_string(&p).unwrap_or_default())?;
            }
        }
    }
    Ok(())
}
