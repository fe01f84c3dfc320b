//! The RPC methods this server serves and their kind (unary or streaming),
//! read from the services' own descriptor sets, so that a method added to the
//! proto is labelled correctly without being listed here.
use prost::Message;
use prost_types::FileDescriptorSet;

/// Unary or streaming, as in `go-grpc-prometheus`'s `grpc_type` label.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RpcKind {
    /// One request, one response.
    Unary,
    /// A stream of requests, one response.
    ClientStream,
    /// One request, a stream of responses.
    ServerStream,
    /// Streams both ways.
    BidiStream,
    /// A path no service of this server knows.
    Unknown,
}

impl RpcKind {
    /// The label value.
    pub fn label(self) -> &'static str {
        match self {
            Self::Unary => "unary",
            Self::ClientStream => "client_stream",
            Self::ServerStream => "server_stream",
            Self::BidiStream => "bidi_stream",
            Self::Unknown => "unknown",
        }
    }

    fn of(client_streaming: bool, server_streaming: bool) -> Self {
        match (client_streaming, server_streaming) {
            (false, false) => Self::Unary,
            (true, false) => Self::ClientStream,
            (false, true) => Self::ServerStream,
            (true, true) => Self::BidiStream,
        }
    }
}

/// `(service, method, kind)` of every method in an encoded descriptor set.
fn methods_of(encoded: &[u8]) -> Vec<(String, String, RpcKind)> {
    let Ok(set) = FileDescriptorSet::decode(encoded) else {
        return vec![];
    };
    let mut out = vec![];
    for file in &set.file {
        let package = file.package();
        for service in &file.service {
            let full = if package.is_empty() {
                service.name().to_string()
            } else {
                format!("{package}.{}", service.name())
            };
            for m in &service.method {
                out.push((
                    full.clone(),
                    m.name().to_string(),
                    RpcKind::of(m.client_streaming(), m.server_streaming()),
                ));
            }
        }
    }
    out
}

/// Every method served: `lfd.v1`, `grpc.health.v1` and server reflection v1.
pub fn known_methods() -> Vec<(String, String, RpcKind)> {
    let mut out = methods_of(lfd_proto::FILE_DESCRIPTOR_SET);
    out.extend(methods_of(tonic_health::pb::FILE_DESCRIPTOR_SET));
    out.push((
        "grpc.reflection.v1.ServerReflection".into(),
        "ServerReflectionInfo".into(),
        RpcKind::BidiStream,
    ));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kinds_come_from_the_descriptors() {
        let all = known_methods();
        let kind = |s: &str, m: &str| {
            all.iter()
                .find(|(a, b, _)| a == s && b == m)
                .map(|(_, _, k)| *k)
        };
        assert_eq!(
            kind("lfd.v1.SkillService", "Reproduce"),
            Some(RpcKind::Unary)
        );
        assert_eq!(
            kind("lfd.v1.SkillService", "TrainSkill"),
            Some(RpcKind::ServerStream)
        );
        assert_eq!(
            kind("lfd.v1.SkillService", "UploadDemonstrations"),
            Some(RpcKind::ClientStream)
        );
        assert_eq!(
            kind("grpc.health.v1.Health", "Watch"),
            Some(RpcKind::ServerStream)
        );
        assert_eq!(
            kind("lfd.v1.SkillService", "Track"),
            Some(RpcKind::BidiStream)
        );
        assert_eq!(kind("lfd.v1.SkillService", "Nope"), None);
    }
}
