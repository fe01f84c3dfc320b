//! Compiles `lfd/v1/*.proto` with the pure-Rust `protox` compiler (no system
//! `protoc`), generates prost/tonic code, and writes the descriptor set that
//! server reflection serves.
use prost::Message;
use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let protos = ["lfd/v1/skill_service.proto"];
    for p in &protos {
        println!("cargo:rerun-if-changed={p}");
    }
    let fds = protox::compile(protos, ["."])?;
    let out = PathBuf::from(std::env::var("OUT_DIR")?);
    let fds_path = out.join("lfd_descriptor.bin");
    std::fs::write(&fds_path, fds.encode_to_vec())?;
    tonic_prost_build::configure()
        .build_server(true)
        .build_client(true)
        .skip_protoc_run()
        .file_descriptor_set_path(&fds_path)
        .compile_protos(&protos, &["."])?;
    Ok(())
}
