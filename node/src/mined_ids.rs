//! Ids of the updates the best chain took lately, kept past the staleness window that
//! bounds the mempool's own record of them.
//!
//! Why: a stem node whose embargo fires for an update it never saw on gossip has to tell
//! an update a relay's miner took straight from its pool (the stem worked) from one that
//! died on the stem (a relay swallowed it). The embargo fires seconds after the hop, when
//! the update's base has often left the window already.

use std::collections::{HashMap, VecDeque};

use swarm_chain::MsgId;

/// Ids remembered: 128 blocks of 32 updates.
pub const MAX_MINED_IDS: usize = 4096;

/// The ids, oldest first.
#[derive(Debug, Default)]
pub struct MinedIds {
    order: VecDeque<MsgId>,
    /// Whether this node mined the block.
    set: HashMap<MsgId, bool>,
}

impl MinedIds {
    /// A block on the best chain carried `id`; `here`: this node mined it.
    pub fn insert(&mut self, id: MsgId, here: bool) {
        if self.set.insert(id, here).is_some() {
            return;
        }
        self.order.push_back(id);
        while self.order.len() > MAX_MINED_IDS {
            if let Some(old) = self.order.pop_front() {
                self.set.remove(&old);
            }
        }
    }

    /// A reorg took `id`'s block off the best chain.
    pub fn remove(&mut self, id: &MsgId) {
        if self.set.remove(id).is_some() {
            self.order.retain(|x| x != id);
        }
    }

    /// Whether the best chain carries `id` (as far as this record reaches back), and if
    /// so whether this node mined its block.
    pub fn get(&self, id: &MsgId) -> Option<bool> {
        self.set.get(id).copied()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn id(i: usize) -> MsgId {
        let mut b = [0u8; 32];
        b[..8].copy_from_slice(&(i as u64).to_le_bytes());
        MsgId::from_bytes(b)
    }

    #[test]
    fn keeps_the_latest_and_forgets_what_a_reorg_returned() {
        let mut m = MinedIds::default();
        for i in 0..MAX_MINED_IDS + 5 {
            m.insert(id(i), i % 2 == 0);
        }
        assert_eq!(m.get(&id(4)), None, "the oldest made room");
        assert_eq!(m.get(&id(5)), Some(false));
        assert_eq!(m.get(&id(6)), Some(true), "mined here");
        m.insert(id(5), false);
        assert_eq!(m.order.len(), MAX_MINED_IDS, "an id is held once");
        m.remove(&id(7));
        assert_eq!(m.get(&id(7)), None);
        assert_eq!(m.order.len(), MAX_MINED_IDS - 1);
    }
}
