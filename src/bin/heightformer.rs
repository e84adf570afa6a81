//! The `heightformer` command line.

use anyhow::Result;

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.first().map(String::as_str) {
        Some("adapters") => {
            for line in heightformer::gpu::list_adapters() {
                println!("{line}");
            }
        }
        Some("info") | None => {
            let gpu = heightformer::Gpu::new(&heightformer::gpu::GpuOptions::from_env())?;
            println!("{}", gpu.describe());
        }
        Some(other) => anyhow::bail!("unknown command `{other}` (commands: info, adapters)"),
    }
    Ok(())
}
