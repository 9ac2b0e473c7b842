//! What travels through JetStream: a job message (what a worker needs to compute a
//! descriptor, JSON) and a result message (a JSON header, then the values as little-endian
//! f32). Both start with a format version, so a newer worker can refuse an older message
//! instead of misreading it.

use serde::{Deserialize, Serialize};
use tdsearch_store::{
    ContentHash, JobId, JobRecord, JobState, ShapeId, ShapeRecord, ShapeStatus, StoredDescriptor,
};

/// Version of both message formats.
pub(crate) const WIRE_V1: u8 = 1;

/// A job: the shape fields a worker reads, the job's identity, and the attempts it used
/// before this message was published (a job given back is republished, so JetStream's
/// delivery count restarts; the sum is the job's attempt count).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct JobMsg {
    pub(crate) v: u8,
    pub(crate) job: String,
    pub(crate) shape: String,
    pub(crate) descriptor_id: String,
    pub(crate) mesh_hash: String,
    pub(crate) format: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(crate) name: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(crate) label: Option<String>,
    pub(crate) n_vertices: u64,
    pub(crate) n_faces: u64,
    pub(crate) created_at_ms: u64,
    pub(crate) attempts_before: u32,
    /// Times the descriptor computation of this job crashed (its compute process died, or the
    /// process holding it died in a way attributed to it): what fails a poison job.
    #[serde(default)]
    pub(crate) crashes: u32,
}

impl JobMsg {
    pub(crate) fn new(job: &JobRecord, shape: &ShapeRecord, attempts_before: u32) -> JobMsg {
        JobMsg {
            v: WIRE_V1,
            job: job.id.to_string(),
            shape: shape.id.to_string(),
            descriptor_id: job.descriptor_id.clone(),
            mesh_hash: shape.mesh_hash.to_string(),
            format: shape.format.clone(),
            name: shape.name.clone(),
            label: shape.label.clone(),
            n_vertices: shape.n_vertices,
            n_faces: shape.n_faces,
            created_at_ms: job.created_at_ms,
            attempts_before,
            crashes: 0,
        }
    }

    pub(crate) fn encode(&self) -> Vec<u8> {
        serde_json::to_vec(self).expect("a job message serialises")
    }

    pub(crate) fn decode(bytes: &[u8]) -> Result<JobMsg, String> {
        let m: JobMsg =
            serde_json::from_slice(bytes).map_err(|e| format!("unreadable job message: {e}"))?;
        if m.v != WIRE_V1 {
            return Err(format!("job message version {} (this build reads {WIRE_V1})", m.v));
        }
        Ok(m)
    }

    pub(crate) fn job_id(&self) -> Result<JobId, String> {
        self.job.parse().map_err(|_| format!("bad job id `{}`", self.job))
    }

    /// The job and shape as a claimer sees them (`attempts` counting this delivery). The
    /// shape's metadata is not carried: computing never reads it.
    pub(crate) fn claimed(&self, attempts: u32) -> Result<tdsearch_store::Claimed, String> {
        let id = self.job_id()?;
        let shape_id: ShapeId =
            self.shape.parse().map_err(|_| format!("bad shape id `{}`", self.shape))?;
        let mesh_hash: ContentHash =
            self.mesh_hash.parse().map_err(|_| format!("bad mesh hash `{}`", self.mesh_hash))?;
        Ok(tdsearch_store::Claimed {
            job: JobRecord {
                id,
                shape_id,
                descriptor_id: self.descriptor_id.clone(),
                state: JobState::Pending,
                attempts,
                created_at_ms: self.created_at_ms,
                finished_at_ms: None,
            },
            shape: ShapeRecord {
                id: shape_id,
                name: self.name.clone(),
                label: self.label.clone(),
                metadata: Default::default(),
                external_id: None,
                collection: tdsearch_store::DEFAULT_COLLECTION.to_owned(),
                mesh_hash,
                format: self.format.clone(),
                n_vertices: self.n_vertices,
                n_faces: self.n_faces,
                created_at_ms: self.created_at_ms,
                status: ShapeStatus::Queued,
                job_id: Some(id),
                descriptor_id: self.descriptor_id.clone(),
            },
        })
    }
}

/// The JSON head of a result message.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct ResultHead {
    v: u8,
    job: String,
    shape: String,
    descriptor_id: String,
    /// `None`: computed (values follow); `Some`: failed with this reason.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    failed: Option<String>,
    compute_ms: f64,
    n_values: usize,
    /// Length of the per-vertex field after the values (`None`: no field).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    n_field: Option<usize>,
    /// The job's attempts when it was computed (its deliveries plus those of earlier
    /// messages); 0 from workers older than this field.
    #[serde(default)]
    attempts: u32,
}

/// A worker's result for one job.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct ResultMsg {
    pub(crate) job: JobId,
    pub(crate) shape: ShapeId,
    pub(crate) descriptor_id: String,
    pub(crate) outcome: Result<StoredDescriptor, String>,
    /// The job's attempts, this one included (what the primary's job view shows).
    pub(crate) attempts: u32,
}

impl ResultMsg {
    /// `u32 LE head length ++ head JSON ++ values (f32 LE) ++ field (f32 LE)`.
    pub(crate) fn encode(&self) -> Vec<u8> {
        let (failed, compute_ms, values, field) = match &self.outcome {
            Ok(d) => (None, d.compute_ms, d.values.as_slice(), d.field.as_deref()),
            Err(reason) => (Some(reason.clone()), 0.0, &[][..], None),
        };
        let head = ResultHead {
            v: WIRE_V1,
            job: self.job.to_string(),
            shape: self.shape.to_string(),
            descriptor_id: self.descriptor_id.clone(),
            failed,
            compute_ms,
            n_values: values.len(),
            n_field: field.map(<[f32]>::len),
            attempts: self.attempts,
        };
        let head = serde_json::to_vec(&head).expect("a result head serialises");
        let n = values.len() + field.map_or(0, <[f32]>::len);
        let mut out = Vec::with_capacity(4 + head.len() + 4 * n);
        out.extend_from_slice(&(head.len() as u32).to_le_bytes());
        out.extend_from_slice(&head);
        for x in values.iter().chain(field.unwrap_or(&[])) {
            out.extend_from_slice(&x.to_le_bytes());
        }
        out
    }

    pub(crate) fn decode(bytes: &[u8]) -> Result<ResultMsg, String> {
        let bad = |why: &str| format!("unreadable result message: {why}");
        let len: [u8; 4] =
            bytes.get(..4).and_then(|b| b.try_into().ok()).ok_or_else(|| bad("too short"))?;
        let len = u32::from_le_bytes(len) as usize;
        let head = bytes.get(4..4 + len).ok_or_else(|| bad("head cut short"))?;
        let head: ResultHead = serde_json::from_slice(head).map_err(|e| bad(&e.to_string()))?;
        if head.v != WIRE_V1 {
            return Err(format!("result message version {} (this build reads {WIRE_V1})", head.v));
        }
        let body = &bytes[4 + len..];
        let n_field = head.n_field.unwrap_or(0);
        let expected = head.n_values.checked_add(n_field).and_then(|n| n.checked_mul(4));
        if expected != Some(body.len()) {
            return Err(bad("body length does not match the head"));
        }
        let floats: Vec<f32> = body
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().expect("chunks of 4")))
            .collect();
        let job = head.job.parse().map_err(|_| bad("job id"))?;
        let shape = head.shape.parse().map_err(|_| bad("shape id"))?;
        let outcome = match head.failed {
            Some(reason) => Err(reason),
            None => Ok(StoredDescriptor {
                values: floats[..head.n_values].to_vec(),
                field: head.n_field.map(|_| floats[head.n_values..].to_vec()),
                compute_ms: head.compute_ms,
            }),
        };
        Ok(ResultMsg {
            job,
            shape,
            descriptor_id: head.descriptor_id,
            outcome,
            attempts: head.attempts,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn results_round_trip_bit_exactly() {
        let d = StoredDescriptor {
            values: vec![0.1, -3.5e-20, f32::MAX, 1.0 / 3.0],
            field: Some(vec![2.0, f32::MIN_POSITIVE]),
            compute_ms: 12.5,
        };
        for outcome in [Ok(d.clone()), Ok(StoredDescriptor { field: None, ..d }), Err("no".into())]
        {
            let m = ResultMsg {
                job: JobId::from_u128(7),
                shape: ShapeId::from_u128(9),
                descriptor_id: "hybrid/v1".into(),
                outcome,
                attempts: 2,
            };
            assert_eq!(ResultMsg::decode(&m.encode()).unwrap(), m);
        }
    }

    #[test]
    fn damaged_results_are_refused_not_misread() {
        let m = ResultMsg {
            job: JobId::from_u128(7),
            shape: ShapeId::from_u128(9),
            descriptor_id: "x".into(),
            outcome: Ok(StoredDescriptor { values: vec![1.0; 3], field: None, compute_ms: 1.0 }),
            attempts: 1,
        };
        let bytes = m.encode();
        assert!(ResultMsg::decode(&bytes[..bytes.len() - 1]).is_err());
        assert!(ResultMsg::decode(&bytes[..3]).is_err());
        assert!(ResultMsg::decode(&[255, 255, 255, 255, 0]).is_err());
        assert!(JobMsg::decode(b"{\"v\":2}").is_err());
    }
}
