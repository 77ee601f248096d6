//! Sync requests in flight: the reply channel of each outbound request until its response
//! (or failure) arrives, and the response channel of each inbound request until the
//! application answers it or it times out. Owned by the event loop.

use std::collections::HashMap;

use libp2p::{
    PeerId,
    request_response::{self, InboundRequestId, OutboundRequestId, ResponseChannel},
};
use tokio::sync::oneshot;
use tracing::{debug, warn};

use super::event::NetworkEvent;
use crate::NodeError;

pub(crate) type ResponseReply = oneshot::Sender<Result<Vec<u8>, NodeError>>;

#[derive(Debug, Default)]
pub(crate) struct Requests {
    outbound: HashMap<OutboundRequestId, ResponseReply>,
    inbound: HashMap<InboundRequestId, ResponseChannel<Vec<u8>>>,
}

impl Requests {
    /// Remembers where the response to an outbound request goes.
    pub(crate) fn sent(&mut self, id: OutboundRequestId, reply: ResponseReply) {
        self.outbound.insert(id, reply);
    }

    /// The channel to answer an inbound request on, if it is still open.
    pub(crate) fn take_inbound(
        &mut self,
        id: InboundRequestId,
    ) -> Option<ResponseChannel<Vec<u8>>> {
        self.inbound.remove(&id)
    }

    /// Puts back a channel the application did not use after all.
    pub(crate) fn restore_inbound(
        &mut self,
        id: InboundRequestId,
        channel: ResponseChannel<Vec<u8>>,
    ) {
        self.inbound.insert(id, channel);
    }

    /// Settles a request-response event; returns the event for the application, if any.
    /// With `room == false` (the application is behind) an inbound request is dropped,
    /// which fails it on the peer's side.
    pub(crate) fn on_event(
        &mut self,
        event: request_response::Event<Vec<u8>, Vec<u8>>,
        room: bool,
    ) -> Option<NetworkEvent> {
        use request_response::{Event, Message};
        match event {
            Event::Message {
                peer,
                message:
                    Message::Request {
                        request_id,
                        request,
                        channel,
                    },
                ..
            } => {
                if !room {
                    warn!(%peer, "application is behind; sync request dropped");
                    return None;
                }
                self.inbound.insert(request_id, channel);
                Some(NetworkEvent::InboundRequest {
                    peer,
                    id: request_id,
                    data: request,
                })
            }
            Event::Message {
                message:
                    Message::Response {
                        request_id,
                        response,
                    },
                ..
            } => {
                if let Some(reply) = self.outbound.remove(&request_id) {
                    let _ = reply.send(Ok(response));
                }
                None
            }
            Event::OutboundFailure {
                peer,
                request_id,
                error,
                ..
            } => {
                debug!(%peer, %error, "sync request failed");
                if let Some(reply) = self.outbound.remove(&request_id) {
                    let _ = reply.send(Err(request_failed(peer, &error)));
                }
                None
            }
            Event::InboundFailure {
                peer,
                request_id,
                error,
                ..
            } => {
                debug!(%peer, %error, "inbound sync request failed");
                self.inbound.remove(&request_id);
                None
            }
            Event::ResponseSent { .. } => None,
        }
    }
}

fn request_failed(peer: PeerId, error: &request_response::OutboundFailure) -> NodeError {
    NodeError::Request {
        peer: peer.to_string(),
        reason: error.to_string(),
    }
}
