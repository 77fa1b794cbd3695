//! The command line. clap types stay in this module: each command resolves its arguments into typed
//! jobs of the library before any work starts.

mod bench;
mod clean;
mod compare;
mod composite;
mod convert;
mod edit;
mod eval;
mod export;
mod fuzz;
mod floaters;
mod import;
mod info;
mod render;
mod synth;
mod train;
mod view;

use clap::{Parser, Subcommand};

#[derive(Parser, Debug)]
#[command(name = "cnerf", version, about = "Control-NeRF scene editing: feature volumes with one shared renderer")]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Describe a dataset (frames, resolution, intrinsics, bounds) or an image (PNG / EXR).
    Info(info::InfoArgs),
    /// Render a procedural scene or composite (RON) into a NeRF-synthetic dataset.
    Synth(synth::SynthArgs),
    /// Measure speed: MLP GFLOP/s against the FMA peak, training samples/s, render ms per frame.
    Bench(bench::BenchArgs),
    /// Train one or more scenes with one shared renderer, coarse to fine.
    Train(train::TrainArgs),
    /// Fit a new scene's volume against a frozen renderer.
    Fit(train::FitArgs),
    /// Render a run's volumes (or volume files) from dataset views, an orbit or a camera path.
    Render(render::RenderArgs),
    /// Render a dataset split and report PSNR / SSIM against it.
    Eval(eval::EvalArgs),
    /// Apply a RON edit script: insert, copy, move, remove or crop regions of volumes; write and render.
    Edit(edit::EditArgs),
    /// Runs side by side: one PSNR-against-seconds plot of them all, a table of PSNR at given
    /// seconds, samples/s and memory.
    Compare(compare::CompareArgs),
    /// Merge rendered EXR layers (RGBA + Z) by depth, per pixel.
    Composite(composite::CompositeArgs),
    /// Rewrite a volume file dense or sparse (only the bricks near density); bake an instance file.
    Convert(convert::ConvertArgs),
    /// Import camera poses from another tool (COLMAP) into a dataset.
    Import(import::ImportArgs),
    /// Empty what the training photos do not need: floaters that change no training ray's colour.
    Clean(clean::CleanArgs),
    /// Measure floaters: opacity left on environment-only rays seen from farther than any training camera.
    Floaters(floaters::FloatersArgs),
    /// Serve a live view in the browser: a run, volume files or an edit script (followed as it changes).
    View(view::ViewArgs),
    /// Export a volume's surface: a coloured mesh (.ply, .obj, .glb) or point cloud (.ply).
    Export(export::ExportArgs),
    /// Fuzz the file readers (mutation-based; see src/fuzz).
    #[command(hide = true)]
    Fuzz(fuzz::FuzzArgs),
}

/// Parse the process arguments and run the command.
pub fn run() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Info(a) => info::run(&a),
        Command::Bench(a) => bench::run(&a),
        Command::Synth(a) => synth::run(&a),
        Command::Train(a) => train::run_train(&a),
        Command::Fit(a) => train::run_fit(&a),
        Command::Render(a) => render::run(&a),
        Command::Eval(a) => eval::run(&a),
        Command::Edit(a) => edit::run(&a),
        Command::Composite(a) => composite::run(&a),
        Command::Compare(a) => compare::run(&a),
        Command::Convert(a) => convert::run(&a),
        Command::Import(a) => import::run(&a),
        Command::Floaters(a) => floaters::run(&a),
        Command::Clean(a) => clean::run(&a),
        Command::Export(a) => export::run(&a),
        Command::View(a) => view::run(&a),
        Command::Fuzz(a) => fuzz::run(&a),
    }
}
