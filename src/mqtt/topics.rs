//! Where everything goes on the broker. One device's topics all sit under
//! `<prefix>/<room>/<device>/`, so a care home's dashboard subscribes to
//! `nuni/+/+/state` and an ACL grants a device its own subtree
//! (`nuni/room-12/nuni/#`) and Home Assistant the command topics.

/// One device's topic layout, and its identity in Home Assistant.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Topics {
    /// `<prefix>/<room>/<device>`.
    pub base: String,
    /// `nuni_<room>_<device>`: Home Assistant's node id, the root of every
    /// entity's `unique_id`.
    pub node: String,
    /// Home Assistant's discovery prefix; `None`: no discovery.
    pub discovery: Option<String>,
}

/// The commands a broker client may send, each on `<base>/<name>/set`.
pub const COMMANDS: [&str; 4] = ["privacy", "answer", "ack", "snooze"];

impl Topics {
    pub fn new(prefix: &str, room: &str, device: &str, discovery: &str) -> Topics {
        let (room, device) = (slug(room), slug(device));
        Topics {
            base: format!("{prefix}/{room}/{device}"),
            node: format!("nuni_{room}_{device}").replace('-', "_"),
            discovery: (!discovery.is_empty()).then(|| discovery.to_owned()),
        }
    }

    /// `online`/`offline`, retained; the last will says `offline`.
    pub fn availability(&self) -> String {
        format!("{}/availability", self.base)
    }

    /// The controller's view as JSON, retained.
    pub fn state(&self) -> String {
        format!("{}/state", self.base)
    }

    /// Camera, stream and perception health, retained.
    pub fn health(&self) -> String {
        format!("{}/health", self.base)
    }

    /// The last alert and its acknowledgement, retained.
    pub fn alert(&self) -> String {
        format!("{}/alert", self.base)
    }

    /// Episodes as `new`/`update`/`end`, not retained.
    pub fn events(&self) -> String {
        format!("{}/events", self.base)
    }

    pub fn command(&self, name: &str) -> String {
        format!("{}/{name}/set", self.base)
    }

    /// Which command a topic is, if it is one of this device's.
    pub fn command_of<'t>(&self, topic: &'t str) -> Option<&'t str> {
        let name = topic
            .strip_prefix(self.base.as_str())?
            .strip_prefix('/')?
            .strip_suffix("/set")?;
        COMMANDS.contains(&name).then_some(name)
    }

    /// Home Assistant's birth and will messages.
    pub fn ha_status(&self) -> Option<String> {
        self.discovery.as_ref().map(|d| format!("{d}/status"))
    }

    /// One entity's discovery topic.
    pub fn config(&self, component: &str, object: &str) -> Option<String> {
        self.discovery
            .as_ref()
            .map(|d| format!("{d}/{component}/{}/{object}/config", self.node))
    }

    /// The MQTT client id: unique per device as the topics are.
    pub fn client_id(&self) -> String {
        format!("nuni-{}", self.node.trim_start_matches("nuni_"))
    }
}

/// A room or device name as one topic level: lower case letters, digits,
/// `-` and `_` (so "Room 12" is `room_12`); never a wildcard or a `/`.
pub fn slug(name: &str) -> String {
    let mut out = String::new();
    for c in name.trim().chars().flat_map(char::to_lowercase) {
        let c = if c.is_ascii_alphanumeric() || c == '-' {
            c
        } else {
            '_'
        };
        if !(c == '_' && out.ends_with('_')) {
            out.push(c);
        }
    }
    let out = out.trim_matches('_');
    if out.is_empty() {
        "_".into()
    } else {
        out.into()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn room_and_device_make_one_level_each_and_commands_are_recognised() {
        let t = Topics::new("nuni", "Room 12 / East", "Nuni#2", "homeassistant");
        assert_eq!(t.base, "nuni/room_12_east/nuni_2");
        assert_eq!(t.node, "nuni_room_12_east_nuni_2");
        assert_eq!(t.client_id(), "nuni-room_12_east_nuni_2");
        assert_eq!(
            t.command_of("nuni/room_12_east/nuni_2/privacy/set"),
            Some("privacy")
        );
        assert_eq!(t.command_of("nuni/room_12_east/nuni_2/reboot/set"), None);
        assert_eq!(t.command_of("nuni/room_12_east/nuni_2x/privacy/set"), None);
        assert_eq!(
            t.config("switch", "privacy").as_deref(),
            Some("homeassistant/switch/nuni_room_12_east_nuni_2/privacy/config")
        );
        assert_eq!(
            Topics::new("nuni", "a", "b", "").config("switch", "x"),
            None
        );
        assert_eq!(slug("  ++  "), "_");
    }
}
