//! New weights for the ECU: signing keys, signed images, and `hugdrl
//! flash` (UDS over ISO-TP on a CAN interface; docs/ecu-update.md).

use anyhow::{bail, Context, Result};
use can_bridge::diag;
use std::path::{Path, PathBuf};

/// Signing keys.
#[derive(clap::Subcommand)]
pub enum KeyCommand {
    /// Generate an Ed25519 signing key: FILE holds its secret seed (hex,
    /// mode 0600), FILE.pub its public key, the one the ECU is configured
    /// with.
    ///
    /// Example: hugdrl key new --out ecu.key
    New {
        /// The key file to write (refused if it exists).
        #[arg(long, default_value = "ecu.key")]
        out: PathBuf,
    },
}

/// `hugdrl flash`'s flags.
#[derive(clap::Args)]
pub struct FlashArgs {
    /// The signed image (`hugdrl export --sign`, `hugdrl policy sign`).
    pub image: PathBuf,
    /// The CAN interface the ECU is on (the project's ISO-TP), `isotp:IFACE` (the kernel's ISO-TP sockets), or an slcan line: `slcan:/dev/ttyACM0`, `slcan:unix:PATH`, `slcan:tcp:HOST:PORT`.
    #[arg(long, default_value = "vcan0")]
    pub interface: String,
    /// The slot to download into: the inactive one (`a` or `b`).
    #[arg(long, default_value = "b")]
    pub slot: String,
    /// The SecurityAccess secret the ECU is configured with (hex).
    #[arg(long, default_value = "0")]
    pub secret: String,
    /// CAN FD frames of 64 bytes (the interface must have the CAN FD MTU).
    #[arg(long)]
    pub fd: bool,
}

pub fn key(cmd: KeyCommand) -> Result<()> {
    let KeyCommand::New { out } = cmd;
    anyhow::ensure!(!out.exists(), "--out {}: exists (a key is not overwritten)", out.display());
    let seed = diag::new_key_seed();
    write_private(&out, &diag::key_hex(&seed))?;
    let pk = diag::key_hex(&diag::public_key(&seed));
    let pub_path = PathBuf::from(format!("{}.pub", out.display()));
    std::fs::write(&pub_path, format!("{pk}\n")).with_context(|| format!("writing {}", pub_path.display()))?;
    println!("wrote {} (secret) and {} (public key {pk})", out.display(), pub_path.display());
    Ok(())
}

fn write_private(path: &Path, text: &str) -> Result<()> {
    use std::io::Write as _;
    use std::os::unix::fs::OpenOptionsExt as _;
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(path)
        .with_context(|| format!("creating {}", path.display()))?;
    writeln!(f, "{text}").with_context(|| format!("writing {}", path.display()))
}

/// The 32-byte seed in a key file.
pub fn load_key(path: &Path) -> Result<[u8; 32]> {
    let text = std::fs::read_to_string(path).with_context(|| format!("--key {}", path.display()))?;
    match diag::parse_key(&text) {
        Some(seed) => Ok(seed),
        None => bail!("--key {}: not a key file (64 hex digits, from `hugdrl key new`)", path.display()),
    }
}

/// Writes `blob` signed with `key` to `out`, after checking the blob as the
/// ECU will.
pub fn sign(blob_path: &Path, key: &Path, out: &Path) -> Result<()> {
    let blob = std::fs::read(blob_path).with_context(|| format!("reading {}", blob_path.display()))?;
    hugdrl_policy::info::blob_info(&blob).with_context(|| format!("{}: not a valid blob", blob_path.display()))?;
    let seed = load_key(key)?;
    let image = diag::sign_image(&blob, &seed);
    hugdrl_sim::io::write_atomic(out, &image)?;
    println!(
        "wrote {} ({} bytes: the blob and its Ed25519 signature under {})",
        out.display(),
        image.len(),
        diag::key_hex(&diag::public_key(&seed))
    );
    Ok(())
}

/// The image path `hugdrl export --sign` and `hugdrl policy sign` write.
#[must_use]
pub fn signed_path(blob: &Path) -> PathBuf {
    PathBuf::from(format!("{}.signed", blob.display()))
}

pub fn flash(args: &FlashArgs) -> Result<()> {
    let Some(slot) = diag::parse_slot(&args.slot) else { bail!("--slot {:?}: expected a or b", args.slot) };
    let secret = diag::parse_secret(&args.secret)
        .with_context(|| format!("--secret {:?}: expected up to 8 hex digits", args.secret))?;
    let image = std::fs::read(&args.image).with_context(|| format!("reading {}", args.image.display()))?;
    anyhow::ensure!(
        image.len() > firmware_core::uds::SIGNATURE_LEN,
        "{}: {} bytes cannot be a blob and its signature",
        args.image.display(),
        image.len()
    );
    let mut tester = open_tester(&args.interface, args.fd)?;
    let bar = indicatif::ProgressBar::new(image.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {bytes}/{total_bytes} {bytes_per_sec} {eta}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let report = tester.flash(&image, slot, secret, |done, _| bar.set_position(done as u64));
    bar.finish_and_clear();
    let r = report.with_context(|| format!("flashing {} over {}", args.image.display(), args.interface))?;
    println!(
        "{} bytes into slot {:?} in {} blocks, {} frames, {:.2} s; checked, activated at the ECU's next boundary",
        r.bytes,
        slot,
        r.blocks,
        r.frames,
        r.elapsed.as_secs_f64()
    );
    Ok(())
}

/// `hugdrl flash`'s tester on `--interface`: an interface that can never
/// open (no such device, no CAN on this kernel) is named as such.
pub fn open_tester(interface: &str, fd: bool) -> Result<diag::Tester<Box<dyn diag::Transport>>> {
    if let Some(why) = can_bridge::link::never_opens(interface).filter(|_| !interface.starts_with("slcan:")) {
        bail!("--interface {interface}: {why}");
    }
    diag::open_tester(interface, fd).with_context(|| format!("--interface {interface}"))
}
