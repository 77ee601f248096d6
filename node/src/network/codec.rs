//! Framing for the sync request-response protocol: one length-prefixed frame per request
//! and per response (u32 big-endian length, then the bytes).
//!
//! The payloads (status, headers by locator, blocks, updates by id) are encoded by the sync
//! layer; here they are opaque bytes. Each direction has a hard size limit that is checked
//! against the length prefix *before* any buffer is sized, and the buffer then grows only
//! as bytes actually arrive, so a peer that claims a large frame and sends nothing costs
//! nothing.

use std::io;

use libp2p::{
    StreamProtocol,
    futures::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt},
    request_response,
};

/// Size limits for sync frames (payload bytes, excluding the 4-byte prefix).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameLimits {
    /// Largest request this node sends or accepts.
    pub max_request_bytes: usize,
    /// Largest response this node sends or accepts.
    pub max_response_bytes: usize,
}

impl Default for FrameLimits {
    /// Requests are small (a locator, a list of ids); responses carry pages of blocks of a
    /// few MiB.
    fn default() -> Self {
        Self {
            max_request_bytes: 256 * 1024,
            max_response_bytes: 8 * 1024 * 1024,
        }
    }
}

/// The request-response codec: length-prefixed opaque frames under [`FrameLimits`].
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct FrameCodec {
    limits: FrameLimits,
}

impl FrameCodec {
    pub(crate) fn new(limits: FrameLimits) -> Self {
        Self { limits }
    }
}

/// Bytes of the length prefix.
const PREFIX: usize = 4;
/// First allocation for an incoming frame; the buffer grows beyond it only as data arrives.
const INITIAL_CAPACITY: usize = 64 * 1024;

fn too_large(what: &str, got: usize, max: usize) -> io::Error {
    io::Error::new(
        io::ErrorKind::InvalidData,
        format!("{what} frame of {got} bytes exceeds the limit of {max}"),
    )
}

/// Reads one frame of at most `max` bytes.
pub(crate) async fn read_frame<T>(io: &mut T, max: usize, what: &str) -> io::Result<Vec<u8>>
where
    T: AsyncRead + Unpin + Send,
{
    let mut prefix = [0u8; PREFIX];
    io.read_exact(&mut prefix).await?;
    let len = usize::try_from(u32::from_be_bytes(prefix)).unwrap_or(usize::MAX);
    if len > max {
        return Err(too_large(what, len, max));
    }
    let mut buf = Vec::with_capacity(len.min(INITIAL_CAPACITY));
    // `len <= max`, and `max` came from our own configuration.
    let want = u64::try_from(len).unwrap_or(u64::MAX);
    io.take(want).read_to_end(&mut buf).await?;
    if buf.len() != len {
        return Err(io::Error::new(
            io::ErrorKind::UnexpectedEof,
            format!("{what} frame truncated: got {} of {len} bytes", buf.len()),
        ));
    }
    Ok(buf)
}

/// Writes one frame, refusing payloads over `max` (the peer would reject them anyway).
pub(crate) async fn write_frame<T>(
    io: &mut T,
    data: &[u8],
    max: usize,
    what: &str,
) -> io::Result<()>
where
    T: AsyncWrite + Unpin + Send,
{
    if data.len() > max {
        return Err(too_large(what, data.len(), max));
    }
    let len = u32::try_from(data.len()).map_err(|_| too_large(what, data.len(), max))?;
    io.write_all(&len.to_be_bytes()).await?;
    io.write_all(data).await?;
    io.flush().await
}

impl request_response::Codec for FrameCodec {
    type Protocol = StreamProtocol;
    type Request = Vec<u8>;
    type Response = Vec<u8>;

    async fn read_request<T>(&mut self, _: &StreamProtocol, io: &mut T) -> io::Result<Vec<u8>>
    where
        T: AsyncRead + Unpin + Send,
    {
        read_frame(io, self.limits.max_request_bytes, "request").await
    }

    async fn read_response<T>(&mut self, _: &StreamProtocol, io: &mut T) -> io::Result<Vec<u8>>
    where
        T: AsyncRead + Unpin + Send,
    {
        read_frame(io, self.limits.max_response_bytes, "response").await
    }

    async fn write_request<T>(
        &mut self,
        _: &StreamProtocol,
        io: &mut T,
        req: Vec<u8>,
    ) -> io::Result<()>
    where
        T: AsyncWrite + Unpin + Send,
    {
        write_frame(io, &req, self.limits.max_request_bytes, "request").await
    }

    async fn write_response<T>(
        &mut self,
        _: &StreamProtocol,
        io: &mut T,
        res: Vec<u8>,
    ) -> io::Result<()>
    where
        T: AsyncWrite + Unpin + Send,
    {
        write_frame(io, &res, self.limits.max_response_bytes, "response").await
    }
}

#[cfg(test)]
mod tests {
    use libp2p::futures::{executor::block_on, io::Cursor};

    use super::*;

    fn framed(data: &[u8]) -> Vec<u8> {
        let mut out = Vec::new();
        block_on(write_frame(
            &mut Cursor::new(&mut out),
            data,
            usize::MAX,
            "t",
        ))
        .unwrap();
        out
    }

    #[test]
    fn round_trips_and_rejects_trailing_truncation() {
        let bytes = framed(b"hello");
        assert_eq!(&bytes[..4], &5u32.to_be_bytes());
        let got = block_on(read_frame(&mut Cursor::new(&bytes), 5, "t")).unwrap();
        assert_eq!(got, b"hello");
        let cut = block_on(read_frame(&mut Cursor::new(&bytes[..7]), 5, "t")).unwrap_err();
        assert_eq!(cut.kind(), io::ErrorKind::UnexpectedEof);
    }

    #[test]
    fn oversize_length_is_refused_before_reading() {
        // A prefix claiming 4 GiB with no body: rejected from the prefix alone.
        let claim = u32::MAX.to_be_bytes();
        let err = block_on(read_frame(&mut Cursor::new(&claim[..]), 1024, "t")).unwrap_err();
        assert_eq!(err.kind(), io::ErrorKind::InvalidData);
        let mut sink = Vec::new();
        let err = block_on(write_frame(&mut Cursor::new(&mut sink), &[0; 9], 8, "t")).unwrap_err();
        assert_eq!(err.kind(), io::ErrorKind::InvalidData);
        assert!(sink.is_empty(), "nothing is written for an oversize frame");
    }
}
