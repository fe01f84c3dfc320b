//! Thin tonic handlers of `lfd.v1.SkillService`: decode with [`crate::convert`],
//! call the [`Engine`], encode; errors go through `From<EngineError> for Status`, the one
//! exhaustive mapping from [`EngineError`] to gRPC status codes.
use std::pin::Pin;
use std::time::Duration;

use futures::Stream;
use lfd_proto::v1 as pb;
use lfd_proto::v1::skill_service_server::SkillService;
use tokio::sync::mpsc;
use tonic::{Code, Request, Response, Status, Streaming};
use tracing::Instrument;

use crate::EngineError;
use crate::convert;
use crate::engine::{CancelToken, Engine, TrainProgress};

/// Longest status message sent, bytes: longer ones are cut (a client's
/// metadata limit must never hide the status itself).
pub const MAX_STATUS_MESSAGE_BYTES: usize = 1000;

/// `m` cut to at most [`MAX_STATUS_MESSAGE_BYTES`] bytes at a character
/// boundary, saying how long it was. Messages quote user input through
/// [`crate::names::quote`], so this is a last line only.
pub fn bounded_message(mut m: String) -> String {
    if m.len() <= MAX_STATUS_MESSAGE_BYTES {
        return m;
    }
    let total = m.len();
    let mut cut = MAX_STATUS_MESSAGE_BYTES - 40;
    while !m.is_char_boundary(cut) {
        cut -= 1;
    }
    m.truncate(cut);
    m.push_str(&format!("…(message cut, {total} bytes)"));
    m
}

/// The one mapping from domain errors to gRPC status codes (the message
/// bounded to [`MAX_STATUS_MESSAGE_BYTES`]); handlers use it through `?`.
impl From<EngineError> for Status {
    fn from(e: EngineError) -> Status {
        status_code_of(e.map_message(bounded_message))
    }
}

/// [`Status::from`] as a function, for `map_err`.
pub fn status_of(e: EngineError) -> Status {
    Status::from(e)
}

fn status_code_of(e: EngineError) -> Status {
    match e {
        EngineError::InvalidArgument(m) => Status::invalid_argument(m),
        EngineError::NotFound(m) => Status::not_found(m),
        EngineError::AlreadyExists(m) => Status::already_exists(m),
        EngineError::FailedPrecondition(m) => Status::failed_precondition(m),
        EngineError::Aborted(m) => Status::aborted(m),
        EngineError::ResourceExhausted(m) => Status::resource_exhausted(m),
        EngineError::Cancelled(m) => Status::cancelled(m),
        EngineError::DeadlineExceeded(m) => Status::deadline_exceeded(m),
        EngineError::Unimplemented(m) => Status::unimplemented(m),
        EngineError::Unavailable(m) => Status::unavailable(m),
        EngineError::Internal(m) => Status::internal(m),
    }
}

/// The deadline a client set with `grpc-timeout`, if any.
pub fn grpc_timeout(md: &tonic::metadata::MetadataMap) -> Option<Duration> {
    let v = md.get("grpc-timeout")?.to_str().ok()?;
    if v.len() < 2 {
        return None;
    }
    let (num, unit) = v.split_at(v.len() - 1);
    let n: u64 = num.parse().ok()?;
    Some(match unit {
        "H" => Duration::from_secs(n.saturating_mul(3600)),
        "M" => Duration::from_secs(n.saturating_mul(60)),
        "S" => Duration::from_secs(n),
        "m" => Duration::from_millis(n),
        "u" => Duration::from_micros(n),
        "n" => Duration::from_nanos(n),
        _ => return None,
    })
}

/// The service implementation.
#[derive(Debug, Clone)]
pub struct SkillServiceImpl {
    engine: Engine,
}

impl SkillServiceImpl {
    /// Handlers over `engine`.
    pub fn new(engine: Engine) -> Self {
        Self { engine }
    }
}

fn page_size(v: i32) -> Result<usize, Status> {
    usize::try_from(v)
        .map_err(|_| Status::invalid_argument(format!("page_size must be >= 0 (0 = 50), got {v}")))
}

fn opt(s: &str) -> Option<&str> {
    (!s.is_empty()).then_some(s)
}

/// Upload stream errors: a message over the size limit becomes RESOURCE_EXHAUSTED.
fn stream_status(s: Status, limit: usize) -> Status {
    if s.code() == Code::OutOfRange || s.message().contains("message length too large") {
        Status::resource_exhausted(format!(
            "a message of the upload is larger than the server's max_message_bytes ({limit} bytes): {}; send the samples in smaller chunks",
            s.message()
        ))
    } else {
        s
    }
}

type TrainStream = Pin<Box<dyn Stream<Item = Result<pb::TrainSkillResponse, Status>> + Send>>;
type TrackStream = Pin<Box<dyn Stream<Item = Result<pb::TrackResponse, Status>> + Send>>;

/// A failure of the Track update stream itself (not of an update).
fn track_inbound_error(s: Status, limit: usize) -> EngineError {
    let s = stream_status(s, limit);
    if s.code() == Code::ResourceExhausted {
        EngineError::ResourceExhausted(s.message().to_string())
    } else {
        EngineError::Cancelled(format!("the update stream failed: {}", s.message()))
    }
}

#[tonic::async_trait]
impl SkillService for SkillServiceImpl {
    async fn create_skill(
        &self,
        request: Request<pb::CreateSkillRequest>,
    ) -> Result<Response<pb::CreateSkillResponse>, Status> {
        let new = convert::new_skill_from_pb(request.into_inner())?;
        let r = self.engine.create_skill(new).await?;
        Ok(Response::new(pb::CreateSkillResponse {
            skill: Some(convert::skill_to_pb(&r)),
        }))
    }

    async fn get_skill(
        &self,
        request: Request<pb::GetSkillRequest>,
    ) -> Result<Response<pb::GetSkillResponse>, Status> {
        let r = request.into_inner();
        let rec = self.engine.get_skill(&r.name, r.revision).await?;
        Ok(Response::new(pb::GetSkillResponse {
            skill: Some(convert::skill_to_pb(&rec)),
        }))
    }

    async fn list_skills(
        &self,
        request: Request<pb::ListSkillsRequest>,
    ) -> Result<Response<pb::ListSkillsResponse>, Status> {
        let r = request.into_inner();
        let page = self
            .engine
            .list_skills(page_size(r.page_size)?, opt(&r.page_token))
            .await?;
        Ok(Response::new(pb::ListSkillsResponse {
            skills: page.items.iter().map(convert::summary_to_pb).collect(),
            next_page_token: page.next_page_token.unwrap_or_default(),
        }))
    }

    async fn delete_skill(
        &self,
        request: Request<pb::DeleteSkillRequest>,
    ) -> Result<Response<pb::DeleteSkillResponse>, Status> {
        let r = request.into_inner();
        self.engine.delete_skill(&r.name, opt(&r.etag)).await?;
        Ok(Response::new(pb::DeleteSkillResponse {}))
    }

    async fn upload_demonstrations(
        &self,
        request: Request<Streaming<pb::UploadDemonstrationsRequest>>,
    ) -> Result<Response<pb::UploadDemonstrationsResponse>, Status> {
        let limit = self.engine.limits().max_message_bytes;
        let mut stream = request.into_inner();
        let first = stream
            .message()
            .await
            .map_err(|s| stream_status(s, limit))?
            .ok_or_else(|| {
                Status::invalid_argument(
                    "the upload stream is empty; the first message must name the skill",
                )
            })?;
        let skill = first.skill.clone();
        let mut up = self
            .engine
            .begin_upload(&skill, opt(&first.etag).map(str::to_string), first.replace)
            .await?;
        if let Some(c) = first.chunk {
            up.push(convert::chunk_from_pb(c)?)?;
        }
        while let Some(m) = stream
            .message()
            .await
            .map_err(|s| stream_status(s, limit))?
        {
            if !m.skill.is_empty() && m.skill != skill {
                return Err(Status::invalid_argument(format!(
                    "the upload stream started with skill {} but a later message names {}; use one stream per skill",
                    crate::names::quote(&skill),
                    crate::names::quote(&m.skill)
                )));
            }
            if let Some(c) = m.chunk {
                up.push(convert::chunk_from_pb(c)?)?;
            }
        }
        let out = up.commit().await?;
        Ok(Response::new(convert::upload_to_pb(&out)))
    }

    type TrainSkillStream = TrainStream;

    async fn train_skill(
        &self,
        request: Request<pb::TrainSkillRequest>,
    ) -> Result<Response<Self::TrainSkillStream>, Status> {
        let cancel = CancelToken::with_timeout(grpc_timeout(request.metadata()));
        let r = request.into_inner();
        let options = convert::train_options_from_pb(r.config.as_ref())?;
        let config = convert::train_config_from_pb(r.config)?;
        let (tx, mut rx) = mpsc::channel::<Result<pb::TrainSkillResponse, Status>>(64);
        // The client going away drops `rx`: cancel the training. The watcher
        // holds a sender, so it is aborted once the final message is queued;
        // otherwise the response stream would never end.
        let watcher = {
            let tx = tx.clone();
            let cancel = cancel.clone();
            tokio::spawn(async move {
                tx.closed().await;
                cancel.cancel();
            })
        };
        let engine = self.engine.clone();
        let mut tracker = convert::ProgressTracker::for_run(&config, &options);
        let ptx = tx.clone();
        tokio::spawn(
            async move {
                let progress = move |p: TrainProgress| {
                    let msg = pb::TrainSkillResponse {
                        event: Some(pb::train_skill_response::Event::Progress(
                            tracker.message(&p),
                        )),
                    };
                    // Progress is advisory: drop it rather than block training.
                    let _ = ptx.try_send(Ok(msg));
                };
                let out = engine
                    .train_skill_with(&r.name, opt(&r.etag), config, options, progress, cancel)
                    .await;
                let last = out.map(|o| pb::TrainSkillResponse {
                    event: Some(pb::train_skill_response::Event::Skill(
                        convert::skill_to_pb(&o.record),
                    )),
                });
                let _ = tx.send(last.map_err(Status::from)).await;
                // Drop every sender so the stream ends after the final skill.
                watcher.abort();
                drop(tx);
            }
            // The training belongs to this call's span (traces, log lines).
            .instrument(tracing::Span::current()),
        );
        // Errors found before training starts become the call's status.
        let first = rx.recv().await;
        let first = match first {
            Some(Err(s)) => return Err(s),
            Some(Ok(m)) => m,
            None => return Err(Status::internal("training task ended without a result")),
        };
        let stream = async_stream_from(first, rx);
        Ok(Response::new(stream))
    }

    async fn reproduce(
        &self,
        request: Request<pb::ReproduceRequest>,
    ) -> Result<Response<pb::ReproduceResponse>, Status> {
        let req = convert::reproduce_from_pb(request.into_inner())?;
        let out = self.engine.reproduce(req).await?;
        Ok(Response::new(convert::reproduction_to_pb(out)))
    }

    type TrackStream = TrackStream;

    async fn track(
        &self,
        request: Request<Streaming<pb::TrackRequest>>,
    ) -> Result<Response<Self::TrackStream>, Status> {
        let limit = self.engine.limits().max_message_bytes;
        let mut inbound = request.into_inner();
        let first = inbound
            .message()
            .await
            .map_err(|s| stream_status(s, limit))?
            .ok_or_else(|| {
                Status::invalid_argument(
                    "the Track stream is empty; the first message must be `open` (skill, start, goal, tool, margin)",
                )
            })?;
        let received = std::time::Instant::now();
        let open = match first.request {
            Some(pb::track_request::Request::Open(o)) => o,
            Some(pb::track_request::Request::Update(_)) => {
                return Err(Status::invalid_argument(
                    "the first message of a Track stream must be `open` (skill, start, goal, tool, margin), got an `update`",
                ));
            }
            None => {
                return Err(Status::invalid_argument(
                    "the first message of a Track stream must be `open` (skill, start, goal, tool, margin); it was empty",
                ));
            }
        };
        let open = convert::track_open_from_pb(open)?;
        let updates = futures::StreamExt::map(
            futures::StreamExt::enumerate(inbound),
            move |(i, m)| match m {
                Ok(m) => convert::track_update_from_pb(i + 1, m),
                Err(s) => Err(track_inbound_error(s, limit)),
            },
        );
        let rx = self.engine.track(open, received, Box::pin(updates)).await?;
        let answers =
            futures::StreamExt::map(tokio_stream::wrappers::ReceiverStream::new(rx), |r| {
                r.map(|x| convert::track_reply_to_pb(x))
                    .map_err(Status::from)
            });
        Ok(Response::new(Box::pin(answers)))
    }

    async fn list_demonstrations(
        &self,
        request: Request<pb::ListDemonstrationsRequest>,
    ) -> Result<Response<pb::ListDemonstrationsResponse>, Status> {
        let r = request.into_inner();
        let l = self.engine.list_demonstrations(&r.name, r.revision).await?;
        Ok(Response::new(convert::listing_to_pb(&l)))
    }

    async fn delete_demonstrations(
        &self,
        request: Request<pb::DeleteDemonstrationsRequest>,
    ) -> Result<Response<pb::DeleteDemonstrationsResponse>, Status> {
        let r = request.into_inner();
        let out = self
            .engine
            .delete_demonstrations(&r.name, &r.ids, opt(&r.etag))
            .await?;
        Ok(Response::new(pb::DeleteDemonstrationsResponse {
            skill: Some(convert::skill_to_pb(&out.record)),
            deleted_ids: out.deleted,
        }))
    }

    async fn list_skill_revisions(
        &self,
        request: Request<pb::ListSkillRevisionsRequest>,
    ) -> Result<Response<pb::ListSkillRevisionsResponse>, Status> {
        let r = request.into_inner();
        let page = self
            .engine
            .list_revisions(&r.name, page_size(r.page_size)?, opt(&r.page_token))
            .await?;
        Ok(Response::new(pb::ListSkillRevisionsResponse {
            revisions: page.items.iter().map(convert::summary_to_pb).collect(),
            next_page_token: page.next_page_token.unwrap_or_default(),
        }))
    }

    async fn rollback_skill(
        &self,
        request: Request<pb::RollbackSkillRequest>,
    ) -> Result<Response<pb::RollbackSkillResponse>, Status> {
        let r = request.into_inner();
        let rec = self
            .engine
            .rollback(&r.name, r.revision, opt(&r.etag))
            .await?;
        Ok(Response::new(pb::RollbackSkillResponse {
            skill: Some(convert::skill_to_pb(&rec)),
        }))
    }

    async fn set_skill_alias(
        &self,
        request: Request<pb::SetSkillAliasRequest>,
    ) -> Result<Response<pb::SetSkillAliasResponse>, Status> {
        let r = request.into_inner();
        let rec = self
            .engine
            .set_alias(&r.name, &r.alias, r.revision, opt(&r.etag))
            .await?;
        Ok(Response::new(pb::SetSkillAliasResponse {
            skill: Some(convert::skill_to_pb(&rec)),
        }))
    }
}

fn async_stream_from(
    first: pb::TrainSkillResponse,
    rx: mpsc::Receiver<Result<pb::TrainSkillResponse, Status>>,
) -> TrainStream {
    let head = futures::stream::once(async move { Ok(first) });
    let rest = tokio_stream::wrappers::ReceiverStream::new(rx);
    Box::pin(futures::StreamExt::chain(head, rest))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_grpc_timeout() {
        let mut md = tonic::metadata::MetadataMap::new();
        assert_eq!(grpc_timeout(&md), None);
        md.insert("grpc-timeout", "250m".parse().unwrap());
        assert_eq!(grpc_timeout(&md), Some(Duration::from_millis(250)));
        md.insert("grpc-timeout", "3S".parse().unwrap());
        assert_eq!(grpc_timeout(&md), Some(Duration::from_secs(3)));
        md.insert("grpc-timeout", "x".parse().unwrap());
        assert_eq!(grpc_timeout(&md), None);
    }

    #[test]
    fn every_error_maps_to_its_code() {
        let cases = [
            (
                EngineError::InvalidArgument("a".into()),
                Code::InvalidArgument,
            ),
            (EngineError::NotFound("a".into()), Code::NotFound),
            (EngineError::AlreadyExists("a".into()), Code::AlreadyExists),
            (
                EngineError::FailedPrecondition("a".into()),
                Code::FailedPrecondition,
            ),
            (EngineError::Aborted("a".into()), Code::Aborted),
            (
                EngineError::ResourceExhausted("a".into()),
                Code::ResourceExhausted,
            ),
            (EngineError::Cancelled("a".into()), Code::Cancelled),
            (
                EngineError::DeadlineExceeded("a".into()),
                Code::DeadlineExceeded,
            ),
            (EngineError::Unimplemented("a".into()), Code::Unimplemented),
            (EngineError::Unavailable("a".into()), Code::Unavailable),
            (EngineError::Internal("a".into()), Code::Internal),
        ];
        for (e, c) in cases {
            assert_eq!(status_of(e).code(), c);
        }
    }

    #[test]
    fn status_messages_stay_under_1_kib() {
        let long = "é".repeat(1 << 19);
        let s = status_of(EngineError::InvalidArgument(long.clone()));
        assert!(s.message().len() < 1024, "{}", s.message().len());
        assert!(s.message().ends_with("(message cut, 1048576 bytes)"));
        let s = status_of(EngineError::NotFound("short".into()));
        assert_eq!(s.message(), "short");
    }
}
