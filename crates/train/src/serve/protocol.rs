//! openpi's wire format (`openpi_client.msgpack_numpy`): msgpack maps whose numpy arrays are
//! maps `{b"__ndarray__": true, b"data": <bytes>, b"dtype": "<f4", b"shape": [K, 7]}` (keys as
//! msgpack bin, as Python's `bytes` pack) and numpy scalars `{b"__npgeneric__": true, b"data":
//! <item>, b"dtype": ...}`. A request is one observation with LIBERO's keys and the instruction
//! under `prompt`; a response is `{"actions": float32 (K, 7), "server_timing": {...}}`; an
//! error is a text frame (`WebsocketClientPolicy.infer` raises it as `RuntimeError`).
use policy::observation::{ImageIn, AGENTVIEW, EEF_POS, EEF_QUAT, GRIPPER_QPOS, WRIST};
use policy::{LiberoObservation, Orientation};
use rmpv::Value;

/// The request key of the instruction (openpi's).
pub const PROMPT: &str = "prompt";

pub fn pack(v: &Value) -> Vec<u8> {
    let mut out = Vec::new();
    // Writing into a Vec cannot fail.
    let _ = rmpv::encode::write_value(&mut out, v);
    out
}

pub fn unpack(bytes: &[u8]) -> Result<Value, String> {
    let mut rd = bytes;
    let v =
        rmpv::decode::read_value_with_max_depth(&mut rd, 64).map_err(|e| format!("the request is not msgpack: {e}"))?;
    if !rd.is_empty() {
        return Err(format!("the request has {} bytes after its msgpack value", rd.len()));
    }
    Ok(v)
}

/// A numpy array as msgpack-numpy packs it.
pub fn ndarray(dtype: &str, shape: &[usize], data: Vec<u8>) -> Value {
    Value::Map(vec![
        (Value::Binary(b"__ndarray__".to_vec()), Value::Boolean(true)),
        (Value::Binary(b"data".to_vec()), Value::Binary(data)),
        (Value::Binary(b"dtype".to_vec()), Value::from(dtype)),
        (Value::Binary(b"shape".to_vec()), Value::Array(shape.iter().map(|&s| Value::from(s as u64)).collect())),
    ])
}

/// The response to one observation: the chunk as float32 (K, 7), and the server's timings.
pub fn response(actions: &[[f32; 7]], infer_ms: f64, queue_ms: f64) -> Value {
    let data: Vec<u8> = actions.iter().flatten().flat_map(|v| v.to_le_bytes()).collect();
    Value::Map(vec![
        (Value::from("actions"), ndarray("<f4", &[actions.len(), 7], data)),
        (
            Value::from("server_timing"),
            Value::Map(vec![
                (Value::from("infer_ms"), Value::from(infer_ms)),
                (Value::from("queue_ms"), Value::from(queue_ms)),
            ]),
        ),
    ])
}

/// JSON (the policy's metadata) as msgpack.
pub fn from_json(v: &serde_json::Value) -> Value {
    match v {
        serde_json::Value::Null => Value::Nil,
        serde_json::Value::Bool(b) => Value::Boolean(*b),
        serde_json::Value::Number(n) => match (n.as_u64(), n.as_i64()) {
            (Some(u), _) => Value::from(u),
            (None, Some(i)) => Value::from(i),
            _ => Value::from(n.as_f64().unwrap_or(f64::NAN)),
        },
        serde_json::Value::String(s) => Value::from(s.as_str()),
        serde_json::Value::Array(a) => Value::Array(a.iter().map(from_json).collect()),
        serde_json::Value::Object(o) => {
            Value::Map(o.iter().map(|(k, v)| (Value::from(k.as_str()), from_json(v))).collect())
        }
    }
}

fn key_is(k: &Value, name: &str) -> bool {
    match k {
        Value::String(s) => s.as_str() == Some(name),
        Value::Binary(b) => b == name.as_bytes(),
        _ => false,
    }
}

fn get<'a>(map: &'a [(Value, Value)], name: &str) -> Option<&'a Value> {
    map.iter().find(|(k, _)| key_is(k, name)).map(|(_, v)| v)
}

/// A decoded msgpack-numpy array: dtype, shape, bytes.
struct Array<'a> {
    dtype: &'a str,
    shape: Vec<usize>,
    data: &'a [u8],
}

fn array<'a>(key: &str, v: &'a Value) -> Result<Option<Array<'a>>, String> {
    let Value::Map(m) = v else { return Ok(None) };
    if get(m, "__ndarray__").is_none() {
        return Ok(None);
    }
    let dtype = get(m, "dtype").and_then(|d| d.as_str()).ok_or_else(|| format!("{key}: an ndarray without a dtype"))?;
    let data = match get(m, "data") {
        Some(Value::Binary(b)) => b.as_slice(),
        _ => return Err(format!("{key}: an ndarray without its data bytes")),
    };
    let shape = match get(m, "shape") {
        Some(Value::Array(s)) => s
            .iter()
            .map(|d| d.as_u64().map(|d| d as usize).ok_or_else(|| format!("{key}: a shape entry {d} that is no size")))
            .collect::<Result<Vec<_>, _>>()?,
        _ => return Err(format!("{key}: an ndarray without a shape")),
    };
    Ok(Some(Array { dtype, shape, data }))
}

fn image<'a>(key: &str, v: &'a Value) -> Result<(Vec<usize>, &'a [u8]), String> {
    let a = array(key, v)?.ok_or_else(|| format!("{key} must be a numpy array (H, W, 3) of uint8"))?;
    if a.dtype != "|u1" {
        return Err(format!("{key} has dtype {}; expected uint8 (|u1)", a.dtype));
    }
    Ok((a.shape, a.data))
}

fn floats(key: &str, v: &Value) -> Result<Vec<f64>, String> {
    if let Some(a) = array(key, v)? {
        let n: usize = a.shape.iter().product();
        let (width, read): (usize, fn(&[u8]) -> f64) = match a.dtype {
            "<f8" => (8, |b| f64::from_le_bytes(b.try_into().unwrap_or([0; 8]))),
            "<f4" => (4, |b| f64::from(f32::from_le_bytes(b.try_into().unwrap_or([0; 4])))),
            d => return Err(format!("{key} has dtype {d}; expected float64 or float32")),
        };
        if a.data.len() != n * width {
            return Err(format!("{key}: shape {:?} needs {} bytes, got {}", a.shape, n * width, a.data.len()));
        }
        return Ok(a.data.chunks_exact(width).map(read).collect());
    }
    match v {
        Value::Array(xs) => {
            xs.iter().map(|x| x.as_f64().ok_or_else(|| format!("{key}: {x} is not a number"))).collect()
        }
        _ => Err(format!("{key} must be a numpy float array or a list of numbers")),
    }
}

/// The observation and instruction of one request.
pub fn observation(
    v: &Value,
    needs_wrist: bool,
    orientation: Orientation,
) -> Result<(LiberoObservation, String), String> {
    observation_parts(v, needs_wrist, orientation).map_err(|e| {
        if e.starts_with("observation: ") {
            e
        } else {
            format!("observation: {e}")
        }
    })
}

fn observation_parts(
    v: &Value,
    needs_wrist: bool,
    orientation: Orientation,
) -> Result<(LiberoObservation, String), String> {
    let Value::Map(m) = v else { return Err("the request must be a map of observation keys".into()) };
    let need = |k: &str| get(m, k).ok_or_else(|| format!("missing key {k}"));
    let prompt = need(PROMPT)?.as_str().ok_or_else(|| format!("{PROMPT} must be a string"))?.to_string();
    let agentview = image(AGENTVIEW, need(AGENTVIEW)?)?;
    let wrist = match get(m, WRIST) {
        Some(w) if needs_wrist => Some(image(WRIST, w)?),
        _ => None,
    };
    let agentview = ImageIn { shape: &agentview.0, data: agentview.1 };
    let wrist = wrist.as_ref().map(|(shape, data)| ImageIn { shape, data });
    let pos = floats(EEF_POS, need(EEF_POS)?)?;
    let quat = floats(EEF_QUAT, need(EEF_QUAT)?)?;
    let grip = floats(GRIPPER_QPOS, need(GRIPPER_QPOS)?)?;
    let obs = LiberoObservation::new(agentview, wrist, &pos, &quat, &grip, orientation, needs_wrist)
        .map_err(|e| e.to_string())?;
    Ok((obs, prompt))
}
