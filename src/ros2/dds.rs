//! ROS 2 over DDS, with no ROS installed: a `ros2-client` context and node on RustDDS, and
//! topics read and written as CDR bytes, which our own codec (the schema's `DecodePlan`)
//! decodes and encodes. The names are ROS 2's middleware names, made by `ros2-client`'s
//! own naming: topic `/joint_states` is DDS topic `rt/joint_states`, type
//! `sensor_msgs/msg/JointState` is DDS type `sensor_msgs::msg::dds_::JointState_`.

use std::path::PathBuf;
use std::time::Duration;

use ros2_client::dds::rustdds::{
    self,
    no_key::{self, DataWriter, SimpleDataReader},
    policy, QosPolicies, QosPolicyBuilder, RTPSEntity, RepresentationIdentifier, TopicKind,
};
use ros2_client::dds::{Context, ContextOptions, Node};
use ros2_client::{MessageTypeName, NodeName, NodeOptions};

/// Why talking to the DDS domain failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DdsError {
    #[error("DDS domain {domain}: {what}: {reason}")]
    Create {
        domain: u16,
        what: String,
        reason: String,
    },
    #[error("DDS topic {topic}: {reason}")]
    Io { topic: String, reason: String },
    #[error("{0:?} is not a ROS 2 message type (pkg/msg/Type)")]
    TypeName(String),
}

/// One message as it travels: the 4-byte encapsulation header, then the CDR body (the
/// layout an MCAP `cdr` message has, which `DecodePlan` reads).
#[derive(Debug, Clone)]
pub struct Cdr(pub Vec<u8>);

/// The RustDDS adapter that hands payloads through as bytes.
#[derive(Debug, Clone, Copy)]
pub struct CdrBytes;

/// A payload in a representation other than plain little-endian CDR (XCDR1).
#[derive(Debug, thiserror::Error)]
#[error("payload is not little-endian CDR (XCDR1); header {0:02x?}")]
pub struct NotCdrLe([u8; 2]);

impl no_key::DeserializerAdapter<Cdr> for CdrBytes {
    type Error = std::convert::Infallible;
    type Decoded = Cdr;
    fn supported_encodings() -> &'static [RepresentationIdentifier] {
        &[
            RepresentationIdentifier::CDR_LE,
            RepresentationIdentifier::CDR_BE,
        ]
    }
    fn transform_decoded(decoded: Cdr) -> Cdr {
        decoded
    }
}

impl no_key::DefaultDecoder<Cdr> for CdrBytes {
    type Decoder = CdrBytes;
    const DECODER: CdrBytes = CdrBytes;
}

impl<'de> no_key::Decode<'de, Cdr> for CdrBytes {
    type Error = std::convert::Infallible;
    fn decode_bytes(
        self,
        input: &'de [u8],
        encoding: RepresentationIdentifier,
    ) -> Result<Cdr, Self::Error> {
        let kind = if encoding == RepresentationIdentifier::CDR_BE {
            0
        } else {
            1
        };
        let mut v = Vec::with_capacity(input.len() + 4);
        v.extend_from_slice(&[0, kind, 0, 0]);
        v.extend_from_slice(input);
        Ok(Cdr(v))
    }
}

impl no_key::SerializerAdapter<Cdr> for CdrBytes {
    type Error = NotCdrLe;
    fn output_encoding() -> RepresentationIdentifier {
        RepresentationIdentifier::CDR_LE
    }
    fn to_bytes(value: &Cdr) -> Result<rustdds::bytes::Bytes, NotCdrLe> {
        match value.0.get(..4) {
            Some([0, 1, _, _]) => Ok(rustdds::bytes::Bytes::copy_from_slice(&value.0[4..])),
            Some([a, b, _, _]) => Err(NotCdrLe([*a, *b])),
            _ => Err(NotCdrLe([0, 0])),
        }
    }
}

/// `/joint_states` -> `rt/joint_states`.
pub fn dds_topic(ros_topic: &str) -> String {
    format!("rt/{}", ros_topic.trim_start_matches('/'))
}

/// `rt/joint_states` -> `/joint_states`; `None` for DDS topics that are not ROS topics
/// (services, actions, DDS's own).
pub fn ros_topic(dds_topic: &str) -> Option<String> {
    dds_topic.strip_prefix("rt/").map(|t| format!("/{t}"))
}

/// `sensor_msgs/msg/JointState` (or `sensor_msgs/JointState`) -> `sensor_msgs::msg::dds_::JointState_`.
pub fn dds_type(ros_type: &str) -> Result<String, DdsError> {
    let parts: Vec<&str> = ros_type.split('/').collect();
    let (pkg, name) = match parts.as_slice() {
        [pkg, "msg", name] | [pkg, name] if !pkg.is_empty() && !name.is_empty() => (*pkg, *name),
        _ => return Err(DdsError::TypeName(ros_type.to_string())),
    };
    Ok(MessageTypeName::new(pkg, name).dds_msg_type())
}

/// `sensor_msgs::msg::dds_::JointState_` -> `sensor_msgs/msg/JointState`.
pub fn ros_type(dds_type: &str) -> Option<String> {
    let (pkg, rest) = dds_type.split_once("::msg::dds_::")?;
    Some(format!("{pkg}/msg/{}", rest.strip_suffix('_')?))
}

/// How a topic is read or written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Delivery {
    /// Best effort, the newest `depth` kept: sensors (matches reliable and best-effort
    /// writers alike).
    Sensor { depth: usize },
    /// Reliable, the newest `depth` kept: commands and status.
    Reliable { depth: usize },
    /// Reliable and transient local (ROS's "latched"): a reader gets the newest `depth`
    /// messages sent before it joined.
    Latched { depth: usize },
}

impl Delivery {
    fn qos(self) -> QosPolicies {
        let reliable = policy::Reliability::Reliable {
            max_blocking_time: rustdds::Duration::from_millis(100),
        };
        let (reliability, durability, depth) = match self {
            Delivery::Sensor { depth } => (
                policy::Reliability::BestEffort,
                policy::Durability::Volatile,
                depth,
            ),
            Delivery::Reliable { depth } => (reliable, policy::Durability::Volatile, depth),
            Delivery::Latched { depth } => (reliable, policy::Durability::TransientLocal, depth),
        };
        QosPolicyBuilder::new()
            .durability(durability)
            .reliability(reliability)
            .history(policy::History::KeepLast {
                depth: depth as i32,
            })
            .build()
    }
}

/// A ROS 2 node in a DDS domain.
pub struct Domain {
    pub id: u16,
    context: Context,
    /// Kept alive: the node is what `ros2 node list` shows.
    _node: Node,
    publisher: rustdds::Publisher,
    subscriber: rustdds::Subscriber,
}

/// A topic someone in the domain publishes.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub struct Published {
    /// ROS name, `/joint_states`.
    pub topic: String,
    /// ROS type, `sensor_msgs/msg/JointState`.
    pub type_name: String,
    /// Some writer of it offers reliable delivery.
    pub reliable: bool,
    /// Some writer of it is transient local: latched, its last messages kept for late readers.
    pub latched: bool,
}

impl Domain {
    /// Joins domain `id` as node `name` (e.g. `soccerdata_drive`).
    pub fn join(id: u16, name: &str) -> Result<Domain, DdsError> {
        let fail = |what: &str| {
            let what = what.to_string();
            move |e: &dyn std::fmt::Display| DdsError::Create {
                domain: id,
                what: what.clone(),
                reason: e.to_string(),
            }
        };
        let context = Context::with_options(ContextOptions::new().domain_id(id))
            .map_err(|e| fail("participant")(&e))?;
        let node_name = NodeName::new("/", name).map_err(|e| fail("node name")(&e))?;
        let node = context
            .new_node(node_name, NodeOptions::new())
            .map_err(|e| fail("node")(&e))?;
        let participant = context.domain_participant();
        let qos = QosPolicyBuilder::new().build();
        let publisher = participant
            .create_publisher(&qos)
            .map_err(|e| fail("publisher")(&e))?;
        let subscriber = participant
            .create_subscriber(&qos)
            .map_err(|e| fail("subscriber")(&e))?;
        Ok(Domain {
            id,
            context,
            _node: node,
            publisher,
            subscriber,
        })
    }

    /// Where errors say messages came from.
    pub fn label(&self) -> PathBuf {
        PathBuf::from(format!("DDS domain {}", self.id))
    }

    /// The ROS topics some writer in the domain (other than ours) offers, with their types
    /// and the delivery the writers offer (a topic with several writers: any reliable, any
    /// latched).
    pub fn published(&self) -> Vec<Published> {
        let participant = self.context.domain_participant();
        let ours = participant.guid().prefix;
        let mut out: Vec<Published> = participant
            .discovered_writers()
            .into_iter()
            .filter(|w| w.writer_proxy.remote_writer_guid.prefix != ours)
            .filter_map(|w| {
                let d = &w.publication_topic_data;
                Some(Published {
                    topic: ros_topic(&d.topic_name)?,
                    type_name: ros_type(&d.type_name)?,
                    reliable: matches!(d.reliability, Some(policy::Reliability::Reliable { .. })),
                    latched: matches!(
                        d.durability,
                        Some(policy::Durability::TransientLocal | policy::Durability::Transient)
                    ),
                })
            })
            .collect();
        out.sort();
        // One entry a topic and type: the writers' offers combined.
        out.dedup_by(|b, a| {
            let same = a.topic == b.topic && a.type_name == b.type_name;
            if same {
                a.reliable |= b.reliable;
                a.latched |= b.latched;
            }
            same
        });
        out
    }

    fn topic(
        &self,
        ros_topic: &str,
        ros_type: &str,
        qos: &QosPolicies,
    ) -> Result<rustdds::Topic, DdsError> {
        self.context
            .domain_participant()
            .create_topic(
                dds_topic(ros_topic),
                dds_type(ros_type)?,
                qos,
                TopicKind::NoKey,
            )
            .map_err(|e| DdsError::Create {
                domain: self.id,
                what: format!("topic {ros_topic}"),
                reason: e.to_string(),
            })
    }

    /// A reader of `ros_topic` as bytes.
    pub fn reader(
        &self,
        ros_topic: &str,
        ros_type: &str,
        delivery: Delivery,
    ) -> Result<Reader, DdsError> {
        let qos = delivery.qos();
        let topic = self.topic(ros_topic, ros_type, &qos)?;
        let inner = self
            .subscriber
            .create_simple_datareader_no_key::<Cdr, CdrBytes>(&topic, Some(qos))
            .map_err(|e| DdsError::Create {
                domain: self.id,
                what: format!("reader of {ros_topic}"),
                reason: e.to_string(),
            })?;
        Ok(Reader {
            topic: ros_topic.to_string(),
            ours: self.context.domain_participant().guid(),
            inner,
        })
    }

    /// Readers of `ros_topic` discovered in the domain (other than ours).
    pub fn subscribers(&self, ros_topic: &str) -> usize {
        let participant = self.context.domain_participant();
        let ours = participant.guid().prefix;
        let name = dds_topic(ros_topic);
        participant
            .discovered_readers()
            .iter()
            .filter(|r| r.reader_proxy.remote_reader_guid.prefix != ours)
            .filter(|r| *r.subscription_topic_data.topic_name() == name)
            .count()
    }

    /// A writer of `ros_topic` from bytes.
    pub fn writer(
        &self,
        ros_topic: &str,
        ros_type: &str,
        delivery: Delivery,
    ) -> Result<Writer, DdsError> {
        let qos = delivery.qos();
        let topic = self.topic(ros_topic, ros_type, &qos)?;
        let inner = self
            .publisher
            .create_datawriter_no_key::<Cdr, CdrBytes>(&topic, Some(qos))
            .map_err(|e| DdsError::Create {
                domain: self.id,
                what: format!("writer of {ros_topic}"),
                reason: e.to_string(),
            })?;
        Ok(Writer {
            topic: ros_topic.to_string(),
            inner,
        })
    }
}

/// One topic read as CDR payloads.
pub struct Reader {
    pub topic: String,
    /// This participant's GUID: messages our own writers sent carry its prefix.
    ours: rustdds::GUID,
    inner: SimpleDataReader<Cdr, CdrBytes>,
}

/// A message read, and whether one of this node's own writers sent it.
#[derive(Debug, Clone)]
pub struct Received {
    pub cdr: Cdr,
    pub ours: bool,
}

impl Reader {
    /// The next received message, if any (never blocks).
    pub fn take(&self) -> Result<Option<Received>, DdsError> {
        self.inner.drain_read_notifications();
        match self.inner.try_take_one() {
            Ok(s) => Ok(s.map(|c| Received {
                ours: c.writer_guid.prefix == self.ours.prefix,
                cdr: c.sample,
            })),
            Err(e) => Err(DdsError::Io {
                topic: self.topic.clone(),
                reason: e.to_string(),
            }),
        }
    }
}

/// One topic written from CDR payloads.
pub struct Writer {
    pub topic: String,
    inner: DataWriter<Cdr, CdrBytes>,
}

impl Writer {
    pub fn write(&self, message: Cdr) -> Result<(), DdsError> {
        if crate::faults::fails("write", &self.topic) {
            return Err(DdsError::Io {
                topic: self.topic.clone(),
                reason: "failed on purpose (SOCCERDATA_FAIL_AT)".into(),
            });
        }
        self.inner.write(message, None).map_err(|e| DdsError::Io {
            topic: self.topic.clone(),
            reason: e.to_string(),
        })
    }

    /// Waits up to `max` for every reliable reader to have what was written.
    pub fn flush(&self, max: Duration) {
        let _ = self.inner.wait_for_acknowledgments(max);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ros_names_map_to_the_middlewares_and_back() {
        assert_eq!(dds_topic("/joint_states"), "rt/joint_states");
        assert_eq!(dds_topic("/camera/image_proc"), "rt/camera/image_proc");
        assert_eq!(
            ros_topic("rt/camera/image_proc").as_deref(),
            Some("/camera/image_proc")
        );
        assert_eq!(ros_topic("rq/add_two_intsRequest"), None);
        for (ros, dds) in [
            (
                "sensor_msgs/msg/JointState",
                "sensor_msgs::msg::dds_::JointState_",
            ),
            (
                "bitbots_msgs/msg/JointCommand",
                "bitbots_msgs::msg::dds_::JointCommand_",
            ),
        ] {
            assert_eq!(dds_type(ros).unwrap(), dds);
            assert_eq!(ros_type(dds).as_deref(), Some(ros));
        }
        assert_eq!(
            dds_type("sensor_msgs/Imu").unwrap(),
            "sensor_msgs::msg::dds_::Imu_"
        );
        assert!(dds_type("JointState").is_err());
        assert_eq!(ros_type("DCPSParticipant"), None);
    }

    #[test]
    fn payloads_pass_through_as_bytes() {
        use no_key::{Decode, SerializerAdapter};
        let body = [7u8, 0, 0, 0, 1, 2, 3, 4];
        let le = CdrBytes
            .decode_bytes(&body, RepresentationIdentifier::CDR_LE)
            .unwrap();
        assert_eq!(le.0[..4], [0, 1, 0, 0]);
        assert_eq!(le.0[4..], body);
        assert_eq!(&CdrBytes::to_bytes(&le).unwrap()[..], &body);
        let be = CdrBytes
            .decode_bytes(&body, RepresentationIdentifier::CDR_BE)
            .unwrap();
        assert_eq!(be.0[..2], [0, 0]);
        assert!(
            CdrBytes::to_bytes(&be).is_err(),
            "big-endian is not re-sent as little"
        );
    }
}
