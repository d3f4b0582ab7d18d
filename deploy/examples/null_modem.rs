//! Two pseudo-terminals joined like a null-modem cable ([`NullModem`]), so that two slcan
//! hosts on one machine (the controller and the plant, or one of them and python-can) talk
//! without an adapter. Prints the two device paths, then runs until interrupted:
//!
//! ```text
//! $ cargo run --release -p valveless-deploy --example null_modem
//! /dev/pts/3 /dev/pts/4
//! $ valveless-plant --bus slcan:/dev/pts/4 … &  valveless-controller --bus slcan:/dev/pts/3 …
//! ```

use std::io::Write;
use valveless_deploy::bus::slcan::NullModem;

fn main() {
    let modem = NullModem::new().unwrap_or_else(|error| {
        eprintln!("{error}");
        std::process::exit(1);
    });
    let [a, b] = modem.paths();
    println!("{a} {b}");
    std::io::stdout().flush().expect("stdout is writable");
    loop {
        std::thread::park();
    }
}
