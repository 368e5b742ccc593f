//! Linux network interfaces as CAN sees them: whether the kernel has
//! SocketCAN, whether an interface is CAN, valid names, and vcan and link
//! state over netlink (`ip link add … type vcan`, `ip link set … up`).

use socketcan::CanInterface;
use std::io;

/// Creates a virtual CAN interface (`ip link add NAME type vcan`), sets the
/// CAN FD MTU when `fd` is true, and brings it up. Needs `CAP_NET_ADMIN`.
///
/// # Errors
/// Netlink refused (no vcan module, no permission).
pub fn create_vcan(name: &str, fd: bool) -> anyhow::Result<()> {
    check_interface_name(name).map_err(|e| anyhow::anyhow!("{name:?}: {e}"))?;
    let iface = match CanInterface::open(name) {
        Ok(i) => i,
        Err(_) => CanInterface::create_vcan(name, None)
            .map_err(|e| anyhow::anyhow!("creating {name}: {}", why_no_vcan(&e.to_string())))?,
    };
    if fd {
        iface.set_mtu(socketcan::nl::Mtu::Fd).map_err(|e| anyhow::anyhow!("{name}: setting the CAN FD MTU: {e}"))?;
    }
    iface.bring_up().map_err(|e| anyhow::anyhow!("{name}: up: {e}"))
}

/// ARPHRD_CAN (`linux/if_arp.h`): the link type of every CAN interface.
pub const ARPHRD_CAN: u32 = 280;

/// The message for a kernel whose `socket(AF_CAN, …)` fails with
/// EAFNOSUPPORT: no SocketCAN at all, so no interface will ever open.
fn no_socketcan(e: &io::Error) -> String {
    format!(
        "this kernel has no SocketCAN (socket(AF_CAN): {e}): load its modules (`modprobe can-raw`, \
         and `modprobe vcan` for a virtual bus) or boot a kernel built with CONFIG_CAN"
    )
}

/// The reason the kernel has no SocketCAN, `None` where it has:
/// `socket(AF_CAN, SOCK_RAW, CAN_RAW)` fails with EAFNOSUPPORT without the
/// `can` and `can-raw` modules.
#[must_use]
pub fn socketcan_missing() -> Option<String> {
    use socket2::{Domain, Protocol, Socket, Type};
    match Socket::new(Domain::from(libc::AF_CAN), Type::RAW, Some(Protocol::from(libc::CAN_RAW))) {
        Err(e) if e.raw_os_error() == Some(libc::EAFNOSUPPORT) => Some(no_socketcan(&e)),
        _ => None,
    }
}

/// Why `ifname` can never open as a CAN interface, so that waiting for it
/// would be in vain: the kernel has no SocketCAN, or the interface exists
/// and is not CAN (`lo`, `eth0`: its link type in sysfs). `None` for a CAN
/// interface and for one that does not exist yet (a USB adapter plugged in
/// later, `ip link add`).
#[must_use]
pub fn never_opens(ifname: &str) -> Option<String> {
    if let Some(why) = socketcan_missing() {
        return Some(why);
    }
    let ty: u32 = std::fs::read_to_string(format!("/sys/class/net/{ifname}/type")).ok()?.trim().parse().ok()?;
    (ty != ARPHRD_CAN).then(|| format!("{ifname} is not a CAN interface (link type {ty}; CAN's is {ARPHRD_CAN})"))
}

/// netlink's answer to a vcan that could not be made, with the cause
/// where one can be found: netlink says only "no netlink ack received"
/// when the kernel has no vcan driver to ack the request with.
fn why_no_vcan(netlink: &str) -> String {
    let module = std::path::Path::new("/sys/module/vcan").exists();
    match (socketcan_missing(), module) {
        (Some(why), _) => format!("{netlink}: {why}"),
        (None, false) => format!(
            "{netlink}: the vcan driver is not loaded (`modprobe vcan`, or a kernel built with CONFIG_CAN_VCAN), \
             or this process lacks CAP_NET_ADMIN"
        ),
        (None, true) => format!("{netlink} (creating a link needs CAP_NET_ADMIN)"),
    }
}

/// Longest Linux interface name, bytes (`IFNAMSIZ` less its NUL).
pub const IFNAME_MAX_BYTES: usize = 15;

/// A name Linux takes for an interface (`dev_valid_name`): 1 to 15 bytes,
/// not `.` or `..`, no `/`, `:` or white space.
///
/// # Errors
/// What is wrong with it.
pub fn check_interface_name(name: &str) -> Result<(), String> {
    if name.is_empty() {
        return Err("an interface name cannot be empty".into());
    }
    if name.len() > IFNAME_MAX_BYTES {
        return Err(format!("an interface name has at most {IFNAME_MAX_BYTES} bytes, this one {}", name.len()));
    }
    if name == "." || name == ".." || name.chars().any(|c| c == '/' || c == ':' || c.is_whitespace()) {
        return Err("an interface name cannot be . or .. or hold '/', ':' or white space".into());
    }
    Ok(())
}

/// Brings an interface up or down (`ip link set NAME up|down`).
///
/// # Errors
/// Netlink refused.
pub fn set_link(name: &str, up: bool) -> anyhow::Result<()> {
    let iface = CanInterface::open(name).map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
    if up { iface.bring_up() } else { iface.bring_down() }.map_err(|e| anyhow::anyhow!("{name}: {e}"))
}
