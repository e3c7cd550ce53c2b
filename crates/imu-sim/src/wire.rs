//! The simulated network on the wire: master frames for the serial link and CAN frames on the
//! bus, encoded by `imu_proto`'s encoders (so every simulated run exercises the real decoders).

use imu_proto::{MAX_RECORDS, MAX_WIRE_LEN, ModuleRecord, encode_frame, record_to_frames};

/// Duration of one CAN frame on the bus between a module's consecutive messages, µs (a 6–8 byte
/// frame at 1 Mbit/s with stuffing, plus the interframe space).
pub const CAN_FRAME_SPACING_US: u64 = 110;

/// Groups records into master frames the way the master's forwarding timer does: every
/// `period_us` it sends one frame with every record that arrived since the previous frame (at most
/// [`MAX_RECORDS`]; a fuller buffer is sent at once in several frames).
#[derive(Debug, Clone)]
pub struct MasterFramer {
    period_us: u64,
    next_send_us: Option<u64>,
    seq: u16,
    pending: Vec<ModuleRecord>,
}

/// One encoded master frame.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EncodedFrame {
    /// Master time at which the frame is sent, µs (unwrapped; the frame carries it modulo 2³²).
    pub t_us: u64,
    /// Frame sequence number.
    pub seq: u16,
    /// COBS-encoded bytes including the trailing 0x00 delimiter.
    pub bytes: Vec<u8>,
}

impl MasterFramer {
    /// A framer sending every `period_us` µs (clamped to ≥ 1).
    pub fn new(period_us: u64) -> Self {
        Self {
            period_us: period_us.max(1),
            next_send_us: None,
            seq: 0,
            pending: Vec::new(),
        }
    }

    /// Adds a record that arrived at master time `t_master_us`; returns the frames sent before it.
    ///
    /// # Errors
    /// The encoder's error (a record with flag bits the format cannot carry).
    pub fn push(
        &mut self,
        record: &ModuleRecord,
        t_master_us: u64,
    ) -> Result<Vec<EncodedFrame>, imu_proto::Error> {
        let mut out = Vec::new();
        let next = *self
            .next_send_us
            .get_or_insert(t_master_us - t_master_us % self.period_us + self.period_us);
        let mut send_at = next;
        while t_master_us > send_at {
            if !self.pending.is_empty() {
                out.push(self.encode(send_at)?);
            }
            send_at += self.period_us;
        }
        self.next_send_us = Some(send_at);
        if self.pending.len() == MAX_RECORDS {
            out.push(self.encode(t_master_us)?);
        }
        self.pending.push(*record);
        Ok(out)
    }

    /// Sends what is still buffered (at the next timer tick).
    ///
    /// # Errors
    /// The encoder's error.
    pub fn finish(&mut self) -> Result<Option<EncodedFrame>, imu_proto::Error> {
        if self.pending.is_empty() {
            return Ok(None);
        }
        let t = self.next_send_us.unwrap_or(0);
        self.encode(t).map(Some)
    }

    fn encode(&mut self, t_us: u64) -> Result<EncodedFrame, imu_proto::Error> {
        let mut buf = [0u8; MAX_WIRE_LEN];
        let n = encode_frame(self.seq, t_us as u32, &self.pending, &mut buf)?;
        self.pending.clear();
        let frame = EncodedFrame {
            t_us,
            seq: self.seq,
            bytes: buf[..n].to_vec(),
        };
        self.seq = self.seq.wrapping_add(1);
        Ok(frame)
    }
}

/// One CAN frame of a record with its time on the bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TimedCanFrame {
    /// Receive time, µs (master clock, unwrapped).
    pub t_us: u64,
    /// 11-bit identifier.
    pub id: u16,
    /// Payload length.
    pub len: u8,
    /// Payload (first `len` bytes).
    pub data: [u8; 8],
}

/// The CAN frames a module sends for `record` (accelerometer first, at `t_master_us`; each
/// further message [`CAN_FRAME_SPACING_US`] later).
pub fn can_frames(record: &ModuleRecord, t_master_us: u64) -> Vec<TimedCanFrame> {
    record_to_frames(record)
        .iter()
        .enumerate()
        .map(|(i, f)| {
            let d = f.data();
            let mut data = [0u8; 8];
            data[..d.len()].copy_from_slice(d);
            TimedCanFrame {
                t_us: t_master_us + i as u64 * CAN_FRAME_SPACING_US,
                id: f.id().as_raw(),
                len: d.len() as u8,
                data,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Scenario, SimOptions, Simulation};
    use imu_proto::FrameDecoder;

    #[test]
    fn frames_decode_back_to_the_records() {
        let sc = Scenario::by_name("fanuc-exp1", 0).unwrap();
        let sim = Simulation::new(&sc, SimOptions::seconds(2.0)).unwrap();
        let mut framer = MasterFramer::new(10_000);
        let mut bytes = Vec::new();
        let mut sent = Vec::new();
        for s in sim {
            for f in framer.push(&s.record, s.t_master_us).unwrap() {
                bytes.extend_from_slice(&f.bytes);
            }
            sent.push(s.record);
        }
        bytes.extend_from_slice(&framer.finish().unwrap().unwrap().bytes);
        let mut dec: Box<FrameDecoder> = Box::default();
        let mut got = Vec::new();
        let mut errors = 0;
        dec.feed_all(
            &bytes,
            |frame| got.extend(frame.records.iter().copied()),
            |_| errors += 1,
        );
        assert_eq!(errors, 0);
        assert_eq!(got, sent);
        // CAN: acc + status (every 100th) + gyro frames per record.
        let frames: usize = sent.iter().map(|r| can_frames(r, 0).len()).sum();
        assert!(frames >= 2 * sent.len());
    }
}
