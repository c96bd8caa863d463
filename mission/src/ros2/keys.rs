//! rmw_zenoh's key expressions for topics (its `docs/design.md`, "Topic and Service name
//! mapping to Zenoh key expressions"), and the `%` mangling the liveliness tokens use.

/// `<domain>/<topic without the leading '/'>/<dds type>/<type hash>`: the key every sample of
/// a topic is put on, `0/robot0/cmd_vel/geometry_msgs::msg::dds_::Twist_/RIHS01_9c45…`.
/// `topic` is fully qualified (`/robot0/cmd_vel`); inner slashes stay.
pub fn topic_key(domain: u32, topic: &str, dds_type: &str, hash: &str) -> String {
    format!("{domain}/{}/{dds_type}/{hash}", topic.trim_matches('/'))
}

/// A name as a liveliness token's field: every `/` becomes `%`, and an empty name is `%`.
pub fn mangle(name: &str) -> String {
    if name.is_empty() {
        "%".into()
    } else {
        name.replace('/', "%")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_and_mangling_follow_the_design() {
        assert_eq!(
            topic_key(0, "/robot0/cmd_vel", "geometry_msgs::msg::dds_::Twist_", "H"),
            "0/robot0/cmd_vel/geometry_msgs::msg::dds_::Twist_/H"
        );
        assert_eq!(mangle("/robot0/cmd_vel"), "%robot0%cmd_vel");
        assert_eq!(mangle(""), "%");
        assert_eq!(mangle("/"), "%");
    }
}
