//! gleam-host: relays sample batches between peers (not yet implemented; see
//! the classroom-system issue).

fn main() {
    eprintln!(
        "gleam-host {}: the relay is not implemented yet (protocol {:?}, version {})",
        env!("CARGO_PKG_VERSION"),
        String::from_utf8_lossy(gleam_proto::ALPN),
        gleam_proto::PROTOCOL_VERSION
    );
    std::process::exit(2);
}
