//! The records of the event stream: one serde type per event, the shapes every output
//! writes. JSON lines, the UDP JSON stream and the MCAP messages are all serialised from
//! these types, and the MCAP JSON schemas are generated from them ([`schema`]), so a field
//! is named, documented and given its unit in one place.
//!
//! Per-gyro values take the container `G`: a plain array in JSON lines (`&[f64]`), an
//! object keyed by gyro name ([`Named`]) where tools plot fields by name (MCAP, UDP).
//! Non-finite numbers are written as `null` (serde_json's rule), and the schemas say so.

use super::{CalibratedSample, RunStats};
use schemars::JsonSchema;
use serde::Serialize;

/// A number that may be `null` in the output (NaN and infinities cannot be JSON numbers),
/// in the unit of the field that holds it. `Num<f32>` holds a number the link carries as an
/// f32 (a result frame's): written as the shortest decimal that reads back to that f32
/// (`0.23893528`, where widened to f64 it would print as `0.23893527686595917`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(transparent)]
pub struct Num<T = f64>(pub T);

impl<T> JsonSchema for Num<T> {
    fn schema_name() -> std::borrow::Cow<'static, str> {
        "NumberOrNull".into()
    }
    fn inline_schema() -> bool {
        true
    }
    fn json_schema(_: &mut schemars::SchemaGenerator) -> schemars::Schema {
        schemars::json_schema!({ "type": ["number", "null"] })
    }
}

/// One value per gyro, keyed by the gyro's name (`g0`, `g1`, ... where the board gave none):
/// `{"x": 0.12, "y": -0.03}`.
#[derive(Debug, Clone, Copy)]
pub struct Named<'a, T> {
    /// The gyros' names, in channel order.
    pub names: &'a [String],
    /// The values, in channel order.
    pub values: &'a [T],
}

impl<T: Serialize> Serialize for Named<'_, T> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut m = s.serialize_map(Some(self.values.len()))?;
        for (i, v) in self.values.iter().enumerate() {
            match self.names.get(i) {
                Some(n) => m.serialize_entry(n, v)?,
                None => m.serialize_entry(&format_args!("g{i}"), v)?,
            }
        }
        m.end()
    }
}

impl<T: JsonSchema> JsonSchema for Named<'_, T> {
    fn schema_name() -> std::borrow::Cow<'static, str> {
        format!("PerGyro_{}", T::schema_name()).into()
    }
    fn inline_schema() -> bool {
        true
    }
    fn json_schema(g: &mut schemars::SchemaGenerator) -> schemars::Schema {
        let item = if T::schema_name() == "double" {
            // A per-gyro number may be null (a diverged filter, an isolated gyro).
            Num::<f64>::json_schema(g)
        } else {
            g.subschema_for::<T>()
        };
        schemars::json_schema!({
            "type": "object",
            "description": "one value per gyro, keyed by the gyro's name",
            "additionalProperties": item,
        })
    }
}

/// Gyros left out of the fusion (bit i: gyro i), written as the list of their indices.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Mask(pub u32);

impl Mask {
    /// No gyro in the set.
    pub fn is_empty(&self) -> bool {
        self.0 == 0
    }
    /// The indices in the set, ascending.
    pub fn indices(self) -> impl Iterator<Item = usize> {
        (0..32).filter(move |i| self.0 >> i & 1 == 1)
    }
}

impl Serialize for Mask {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(self.indices())
    }
}

impl JsonSchema for Mask {
    fn schema_name() -> std::borrow::Cow<'static, str> {
        "GyroIndices".into()
    }
    fn inline_schema() -> bool {
        true
    }
    fn json_schema(_: &mut schemars::SchemaGenerator) -> schemars::Schema {
        schemars::json_schema!({ "type": "array", "items": { "type": "integer", "minimum": 0 } })
    }
}

fn is_zero(v: &u32) -> bool {
    *v == 0
}

fn is_false(v: &bool) -> bool {
    !*v
}

/// A calibrated sample (`/gyro/samples`; the first fields of a JSON line).
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct SampleRecord<G> {
    /// Board sequence number of the sample frame.
    pub seq: u32,
    /// Board time since the first sample, ns (the unwrapped tick counter).
    pub board_time_ns: u64,
    /// Board time mapped to host time, ns since the UNIX epoch.
    pub host_time_ns: i64,
    /// Host time when the sample's bytes were read, ns since the UNIX epoch.
    pub rx_time_ns: i64,
    /// Rate of each gyro, deg/s.
    pub rate_dps: G,
    /// Board temperature, deg C (when the board reports one).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub temperature_c: Option<f64>,
    /// Sequence numbers missing just before this sample (frames lost on the link; never
    /// filled in). Left out when 0.
    #[serde(skip_serializing_if = "is_zero", default)]
    pub lost_before: u32,
    /// The sample arrived after a later one (reordered on the link) and has no estimate.
    /// Left out when false.
    #[serde(skip_serializing_if = "is_false", default)]
    pub late: bool,
    /// The sample's tick counter went backwards (a glitch): its board time is held at the
    /// previous sample's. Left out when false.
    #[serde(skip_serializing_if = "is_false", default)]
    pub tick_glitch: bool,
    /// Indices of the gyros whose count was outside the ADC's range (their rate is null:
    /// not calibrated; the sample has no estimate). Left out when none.
    #[serde(skip_serializing_if = "Mask::is_empty", default)]
    pub out_of_range: Mask,
}

/// The live estimator's output for one sample (the estimate fields of a JSON line).
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct EstimateFields<G> {
    /// Fused angular rate, deg/s.
    pub fused_dps: Num,
    /// One-sigma uncertainty of the fused rate, deg/s.
    pub fused_sigma_dps: Num,
    /// Each gyro's estimated drift, deg/s (null: the gyro is isolated).
    pub drift_dps: G,
    /// One-sigma uncertainty of each drift, deg/s.
    pub drift_sigma_dps: G,
    /// Normalised innovation squared of this update (dimensionless), when the estimator has
    /// innovations.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub nis: Option<Num>,
    /// Gyros left out of the fusion as failing (indices). Left out when none.
    #[serde(skip_serializing_if = "Mask::is_empty", default)]
    pub isolated: Mask,
}

/// `/estimate`: the estimate of one sample, with the sample's sequence number and time.
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct EstimateRecord<G> {
    /// Board sequence number of the sample.
    pub seq: u32,
    /// The sample's board time mapped to host time, ns since the UNIX epoch.
    pub host_time_ns: i64,
    /// The estimate.
    #[serde(flatten)]
    pub estimate: EstimateFields<G>,
}

/// One JSON line of `run` and `replay`: the sample, its estimate when one runs, the raw
/// ADC counts with `--raw`.
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct SampleLine<'a> {
    /// The sample (rates as an array in channel order).
    #[serde(flatten)]
    pub sample: SampleRecord<&'a [f64]>,
    /// The estimate (arrays in channel order).
    #[serde(flatten)]
    pub estimate: Option<EstimateFields<&'a [f64]>>,
    /// Raw ADC counts as received, one per gyro (with `--raw`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub counts: Option<&'a [i32]>,
}

/// One object of the UDP JSON stream (PlotJuggler): the sample and its estimate with named
/// per-gyro fields, and a numeric `timestamp` to plot against.
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct PlotRecord<'a> {
    /// Board time mapped to host time, s since the UNIX epoch (PlotJuggler's time axis).
    pub timestamp: f64,
    /// Board time since the first sample, s.
    pub board_time_s: f64,
    /// The sample.
    #[serde(flatten)]
    pub sample: SampleRecord<Named<'a, f64>>,
    /// The estimate, when one runs.
    #[serde(flatten)]
    pub estimate: Option<EstimateFields<Named<'a, f64>>>,
    /// 1 for a gyro in the fusion, 0 for an isolated one (when an estimator runs).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub healthy: Option<Named<'a, u8>>,
}

/// `/link/raw`: one read from the link, exactly as received: what `replay` feeds through
/// the pipeline again. A byte link (UART, SLCAN) records its bytes, a SocketCAN interface
/// its frames.
#[derive(Debug, Clone, Serialize, serde::Deserialize, JsonSchema)]
pub struct LinkReadRecord {
    /// Host receive time, ns since the UNIX epoch.
    pub rx_ns: i64,
    /// Run time, s since the run began.
    pub now_s: f64,
    /// The bytes read from a byte link, base64.
    #[schemars(extend("contentEncoding" = "base64"))]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub data_b64: Option<String>,
    /// The frames read from a SocketCAN interface, in order.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frames: Option<Vec<CanFrameRecord>>,
}

/// One CAN frame as the kernel handed it over (`/link/raw` of a SocketCAN session).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, serde::Deserialize, JsonSchema)]
pub struct CanFrameRecord {
    /// Kernel receive time (`SO_TIMESTAMPNS`), ns since the UNIX epoch, when known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub t_ns: Option<i64>,
    /// Identifier (11 bits, or 29 when `extended`); for an error frame its error class bits
    /// (linux/can/error.h `CAN_ERR_*`).
    pub id: u32,
    /// A 29-bit identifier.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub extended: bool,
    /// A remote transmission request (no data).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub remote: bool,
    /// A controller error frame.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub error: bool,
    /// Data length code, 0 ..= 8 bytes.
    pub len: u8,
    /// The data bytes, hex (two digits a byte, `len` bytes; none for a remote frame).
    pub data_hex: String,
}

impl CanFrameRecord {
    /// The record of `f`, received at `t_ns`.
    pub fn of(f: &crate::protocol::kframe::KernelFrame, t_ns: Option<i64>) -> CanFrameRecord {
        use crate::protocol::kframe::KernelFrame;
        use std::fmt::Write as _;
        let (id, extended, remote, error, len, data) = match f {
            KernelFrame::Data(d) => (d.id, d.extended, d.remote, false, d.len, d.data()),
            KernelFrame::Error { class, data } => (*class, false, false, true, 8, &data[..]),
        };
        let mut data_hex = String::with_capacity(16);
        if !remote {
            for b in data {
                let _ = write!(data_hex, "{b:02x}");
            }
        }
        CanFrameRecord {
            t_ns,
            id,
            extended,
            remote,
            error,
            len,
            data_hex,
        }
    }

    /// The kernel frame and receive time this record holds; the error names the field.
    pub fn frame(
        &self,
    ) -> Result<(crate::protocol::kframe::KernelFrame, Option<i64>), &'static str> {
        use crate::protocol::can::CanFrame;
        use crate::protocol::kframe::KernelFrame;
        let hex = self.data_hex.as_bytes();
        if !hex.len().is_multiple_of(2) || hex.len() > 16 {
            return Err("data_hex is not 0 to 8 bytes of hex");
        }
        let mut data = [0u8; 8];
        for (i, d) in data.iter_mut().enumerate().take(hex.len() / 2) {
            let s = std::str::from_utf8(&hex[2 * i..2 * i + 2]).unwrap_or("");
            *d = u8::from_str_radix(s, 16).map_err(|_| "data_hex is not hex")?;
        }
        if self.len > 8 {
            return Err("len is over 8");
        }
        let f = if self.error {
            KernelFrame::Error {
                class: self.id,
                data,
            }
        } else {
            KernelFrame::Data(CanFrame {
                id: self.id,
                extended: self.extended,
                remote: self.remote,
                len: self.len,
                data,
            })
        };
        Ok((f, self.t_ns))
    }
}

/// `/log`: a notice (decode error, board status, nack, isolation, link lost), as text.
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct LogRecord<'a> {
    /// The notice as one line of text.
    pub text: &'a str,
}

/// `/results`: a result frame sent back to the board.
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct ResultRecord {
    /// Sequence number of the sample it answers.
    pub sample_seq: u32,
    /// Fused rate, deg/s (the frame's f32).
    pub fused_rate_dps: Num<f32>,
    /// One-sigma of the fused rate, deg/s (the frame's f32).
    pub fused_sigma_dps: Num<f32>,
    /// Drift of each gyro, deg/s, in channel order (the frame's f32).
    pub drift_dps: Vec<Num<f32>>,
    /// One-sigma of each drift, deg/s, in channel order (the frame's f32).
    pub drift_sigma_dps: Vec<Num<f32>>,
}

impl<'a, G> SampleRecord<G> {
    /// The record of `s`, per-gyro values through `per_gyro`.
    pub fn of(s: &'a CalibratedSample, per_gyro: impl Fn(&'a [f64]) -> G) -> SampleRecord<G> {
        SampleRecord {
            seq: s.seq,
            board_time_ns: s.board_time_ns,
            host_time_ns: s.host_time_ns,
            rx_time_ns: s.rx_time_ns,
            rate_dps: per_gyro(&s.rates_dps),
            temperature_c: s.temperature_c,
            lost_before: s.lost_before,
            late: s.late,
            tick_glitch: s.tick_glitch,
            out_of_range: Mask(s.out_of_range),
        }
    }
}

impl<'a, G> EstimateFields<G> {
    /// The fields of `e`, per-gyro values through `per_gyro`.
    pub fn of(
        e: &'a crate::estimate::Estimate,
        per_gyro: impl Fn(&'a [f64]) -> G,
    ) -> EstimateFields<G> {
        EstimateFields {
            fused_dps: Num(e.rate_dps),
            fused_sigma_dps: Num(e.rate_sigma_dps),
            drift_dps: per_gyro(&e.drift_dps),
            drift_sigma_dps: per_gyro(&e.drift_sigma_dps),
            nis: e.nis.map(Num),
            isolated: Mask(e.isolated_mask),
        }
    }
}

impl<'a> SampleLine<'a> {
    /// The JSON line of `s`; `raw` adds the counts.
    pub fn of(s: &'a CalibratedSample, raw: bool) -> SampleLine<'a> {
        SampleLine {
            sample: SampleRecord::of(s, |v| v),
            estimate: s.estimate.as_ref().map(|e| EstimateFields::of(e, |v| v)),
            counts: raw.then(|| s.counts.as_slice()),
        }
    }
}

impl ResultRecord {
    /// The record of a result frame.
    pub fn of(r: &crate::protocol::ResultMsg) -> ResultRecord {
        ResultRecord {
            sample_seq: r.sample_seq,
            fused_rate_dps: Num(r.fused_rate_dps),
            fused_sigma_dps: Num(r.fused_sigma_dps),
            drift_dps: r.gyros.iter().map(|g| Num(g.drift_dps)).collect(),
            drift_sigma_dps: r.gyros.iter().map(|g| Num(g.drift_sigma_dps)).collect(),
        }
    }
}

/// One read from the link, as recorded.
#[derive(Debug, Clone)]
pub struct RawRead {
    /// Host receive time, ns since the UNIX epoch.
    pub rx_ns: i64,
    /// Run time, s.
    pub now_s: f64,
    /// The bytes.
    pub data: Vec<u8>,
}

/// The recorded channels: topic, schema name and the JSON schema of its messages, generated
/// from the record types.
pub fn channels() -> Vec<(&'static str, &'static str, String)> {
    vec![
        (
            "/link/raw",
            "gyrobridge.LinkRead",
            schema::<LinkReadRecord>(),
        ),
        (
            "/gyro/samples",
            "gyrobridge.Sample",
            schema::<SampleRecord<Named<'static, f64>>>(),
        ),
        (
            "/estimate",
            "gyrobridge.Estimate",
            schema::<EstimateRecord<Named<'static, f64>>>(),
        ),
        ("/link/stats", "gyrobridge.Stats", schema::<RunStats>()),
        ("/log", "gyrobridge.Log", schema::<LogRecord<'static>>()),
        ("/results", "gyrobridge.Result", schema::<ResultRecord>()),
    ]
}

/// The JSON schema of `T` (draft 2020-12), as text.
pub fn schema<T: JsonSchema>() -> String {
    schemars::schema_for!(T).to_value().to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> CalibratedSample {
        CalibratedSample {
            seq: 7,
            board_time_ns: 1_000,
            host_time_ns: 2_000,
            rx_time_ns: 3_000,
            rates_dps: vec![0.5, f64::INFINITY],
            counts: crate::protocol::Counts::from_slice(&[1, -2]).unwrap(),
            temperature_c: Some(25.0),
            estimate: Some(crate::estimate::Estimate {
                rate_dps: 0.25,
                rate_sigma_dps: 0.1,
                drift_dps: vec![0.01, f64::NAN],
                drift_sigma_dps: vec![0.02, 0.03],
                nis: None,
                isolated_mask: 0b10,
            }),
            lost_before: 0,
            late: false,
            tick_glitch: false,
            out_of_range: 0,
        }
    }

    #[test]
    fn a_json_line_has_the_documented_fields_and_no_invalid_number() {
        let s = sample();
        let v = serde_json::to_value(SampleLine::of(&s, true)).unwrap();
        assert_eq!(
            v,
            serde_json::json!({
                "seq": 7, "board_time_ns": 1000, "host_time_ns": 2000, "rx_time_ns": 3000,
                "rate_dps": [0.5, null], "temperature_c": 25.0,
                "fused_dps": 0.25, "fused_sigma_dps": 0.1, "drift_dps": [0.01, null],
                "drift_sigma_dps": [0.02, 0.03], "isolated": [1], "counts": [1, -2],
            })
        );
    }

    #[test]
    fn named_fields_take_the_gyro_names() {
        let s = sample();
        let names = vec!["x".to_string()];
        let r = SampleRecord::of(&s, |v| Named {
            names: &names,
            values: v,
        });
        let v = serde_json::to_value(&r).unwrap();
        assert_eq!(v["rate_dps"], serde_json::json!({"x": 0.5, "g1": null}));
    }

    #[test]
    fn the_schemas_describe_the_records_with_units() {
        for (topic, _, text) in channels() {
            let v: serde_json::Value = serde_json::from_str(&text).unwrap();
            assert_eq!(v["type"], "object", "{topic}");
            assert!(v["properties"].is_object(), "{topic}");
        }
        let s: serde_json::Value =
            serde_json::from_str(&schema::<SampleRecord<Named<'static, f64>>>()).unwrap();
        let rate = &s["properties"]["rate_dps"];
        assert_eq!(rate["type"], "object");
        assert_eq!(
            rate["additionalProperties"]["type"],
            serde_json::json!(["number", "null"])
        );
        let required: Vec<&str> = s["required"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_str().unwrap())
            .collect();
        assert!(required.contains(&"seq") && !required.contains(&"lost_before"));
        assert!(
            s["properties"]["board_time_ns"]["description"]
                .as_str()
                .unwrap()
                .contains("ns")
        );
    }

    /// A result frame's f32 values are written as the shortest decimals of those f32s and
    /// read back (as any JSON reader does, to f64, then to f32) to the same bits; a value
    /// that is not finite is `null`.
    #[test]
    fn result_values_are_the_frames_f32s_in_their_shortest_form() {
        let mut gyros = heapless::Vec::new();
        for (d, s) in [(0.238_935_28f32, 1e-3f32), (-8.716_402e-6, f32::NAN)] {
            gyros
                .push(crate::protocol::GyroEstimate {
                    drift_dps: d,
                    drift_sigma_dps: s,
                })
                .unwrap();
        }
        let r = crate::protocol::ResultMsg {
            sample_seq: 3,
            fused_rate_dps: 0.1,
            fused_sigma_dps: 0.182_328_55,
            gyros,
        };
        let text = serde_json::to_string(&ResultRecord::of(&r)).unwrap();
        assert!(text.contains("\"fused_rate_dps\":0.1,"), "{text}");
        assert!(text.contains("0.23893528,"), "{text}");
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        let back = |x: &serde_json::Value| x.as_f64().map(|f| f as f32);
        assert_eq!(back(&v["fused_rate_dps"]), Some(0.1f32));
        assert_eq!(back(&v["fused_sigma_dps"]), Some(r.fused_sigma_dps));
        for (i, g) in r.gyros.iter().enumerate() {
            assert_eq!(
                back(&v["drift_dps"][i]).unwrap().to_bits(),
                g.drift_dps.to_bits()
            );
        }
        assert!(v["drift_sigma_dps"][1].is_null(), "{text}");
    }
}
