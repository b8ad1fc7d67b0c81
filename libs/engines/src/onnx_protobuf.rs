//! Protobuf's wire format, as much of it as rpf reads and writes ONNX files with:
//! the fields of a message, varints, and length-delimited fields. An ONNX file is
//! one ModelProto; rewriting a few of its fields this way copies every other byte
//! as it is and needs no generated code or `onnx` package
//! (`onnx_shape`, and `rpf_model`'s frame path, which cuts and patches the ReID graph).

/// What was wrong with the bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct Malformed(pub &'static str);

/// The wire type of a length-delimited field (bytes, strings, sub-messages).
pub const LEN: u8 = 2;

/// One field of a message: its number, wire type, and the bytes of its value
/// (for a length-delimited field, the payload without its length).
pub struct Field<'a> {
    pub number: u64,
    pub wire: u8,
    pub value: &'a [u8],
    /// The whole field as it is in the buffer (tag, length, payload).
    pub raw: &'a [u8],
}

/// The varint at `pos`, moving `pos` past it.
pub fn varint(buf: &[u8], pos: &mut usize) -> Result<u64, Malformed> {
    let mut v = 0u64;
    for shift in (0..64).step_by(7) {
        let b = *buf.get(*pos).ok_or(Malformed("truncated varint"))?;
        *pos += 1;
        v |= u64::from(b & 0x7f) << shift;
        if b & 0x80 == 0 {
            return Ok(v);
        }
    }
    Err(Malformed("varint longer than 10 bytes"))
}

/// The fields of one message, in order.
pub fn fields(buf: &[u8]) -> Result<Vec<Field<'_>>, Malformed> {
    let mut out = Vec::new();
    let mut pos = 0;
    while pos < buf.len() {
        let start = pos;
        let tag = varint(buf, &mut pos)?;
        let (number, wire) = (tag >> 3, (tag & 7) as u8);
        let value_start;
        match wire {
            0 => {
                value_start = pos;
                varint(buf, &mut pos)?;
            }
            1 => {
                value_start = pos;
                pos += 8;
            }
            LEN => {
                let n = varint(buf, &mut pos)? as usize;
                value_start = pos;
                pos = pos.checked_add(n).ok_or(Malformed("length overflows"))?;
            }
            5 => {
                value_start = pos;
                pos += 4;
            }
            _ => return Err(Malformed("unknown wire type")),
        }
        if pos > buf.len() {
            return Err(Malformed("field runs past its message"));
        }
        out.push(Field { number, wire, value: &buf[value_start..pos], raw: &buf[start..pos] });
    }
    Ok(out)
}

pub fn put_varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

/// A length-delimited field: tag, length, payload.
pub fn put_len(out: &mut Vec<u8>, number: u64, payload: &[u8]) {
    put_varint(out, (number << 3) | u64::from(LEN));
    put_varint(out, payload.len() as u64);
    out.extend_from_slice(payload);
}
