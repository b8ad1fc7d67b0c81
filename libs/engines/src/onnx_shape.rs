//! Free spatial input dimensions of an ONNX model, by rewriting its protobuf.
//!
//! A fully convolutional model exported at one size (YOLOX at 416×416) runs at any
//! size its strides divide, but its file declares the fixed size, and ONNX Runtime
//! refuses any other. Running a 4:3 or 16:9 frame at the smallest size that holds
//! its letterbox instead of the padded square saves the padding's compute (a
//! quarter of YOLOX's on PETS09, more on wide video).
//!
//! The rewrite touches only the declared shapes: the inputs' H and W become named
//! dimensions, the outputs lose their shapes, and the stored intermediate shapes
//! (`value_info`) are dropped so that ONNX Runtime infers them afresh. Every other
//! byte of the model — weights, nodes, opsets, metadata — is copied as it is. No
//! `onnx` package is needed: the few messages touched are walked in protobuf's
//! wire format (ModelProto.graph = 7; GraphProto.input = 11, output = 12,
//! value_info = 13; ValueInfoProto.type = 2; TypeProto.tensor_type = 1;
//! Tensor.shape = 2; TensorShapeProto.dim = 1; Dimension.dim_value = 1,
//! dim_param = 2).

use crate::onnx_protobuf::{fields, put_len, varint, LEN};

/// Why a model could not be rewritten.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ShapeRewriteError {
    #[error("not an ONNX protobuf: {0}")]
    Malformed(#[from] crate::onnx_protobuf::Malformed),
    #[error("the model has no graph")]
    NoGraph,
    #[error("no 4-D input to free H and W of")]
    NoImageInput,
}

/// Rewrites the length-delimited fields `number` of `msg` with `f` (None: drop the field).
fn rewrite_fields(msg: &[u8], mut f: impl FnMut(u64, &[u8]) -> Result<Option<Option<Vec<u8>>>, ShapeRewriteError>) -> Result<Vec<u8>, ShapeRewriteError> {
    let mut out = Vec::with_capacity(msg.len());
    for field in fields(msg)? {
        if field.wire == LEN {
            match f(field.number, field.value)? {
                // Not this function's field: copied as it is.
                None => out.extend_from_slice(field.raw),
                Some(None) => {}
                Some(Some(v)) => put_len(&mut out, field.number, &v),
            }
        } else {
            out.extend_from_slice(field.raw);
        }
    }
    Ok(out)
}

/// A TensorShapeProto's dimension `index` made the named dimension `name`.
fn name_dims(shape: &[u8], names: &[(usize, &str)]) -> Result<Vec<u8>, ShapeRewriteError> {
    let mut index = 0usize;
    rewrite_fields(shape, |number, _| {
        if number != 1 {
            return Ok(None);
        }
        let i = index;
        index += 1;
        Ok(names.iter().find(|(k, _)| *k == i).map(|(_, name)| {
            let mut dim = Vec::new();
            put_len(&mut dim, 2, name.as_bytes());
            Some(dim)
        }))
    })
}

fn dim_count(shape: &[u8]) -> Result<usize, ShapeRewriteError> {
    Ok(fields(shape)?.iter().filter(|f| f.number == 1 && f.wire == LEN).count())
}
/// The tensor shape inside a ValueInfoProto, rewritten by `f` (None: shape dropped).
fn with_tensor_shape(value_info: &[u8], f: &mut impl FnMut(&[u8]) -> Result<Option<Vec<u8>>, ShapeRewriteError>) -> Result<Vec<u8>, ShapeRewriteError> {
    rewrite_fields(value_info, |n, type_proto| {
        if n != 2 {
            return Ok(None);
        }
        Ok(Some(Some(rewrite_fields(type_proto, |n, tensor| {
            if n != 1 {
                return Ok(None);
            }
            Ok(Some(Some(rewrite_fields(tensor, |n, shape| if n != 2 { Ok(None) } else { Ok(Some(f(shape)?)) })?)))
        })?)))
    })
}

/// A dimension's declared size; -1 for a named (free) one.
fn dim_sizes(shape: &[u8]) -> Result<Vec<i64>, ShapeRewriteError> {
    let mut sizes = Vec::new();
    for dim in fields(shape)?.iter().filter(|f| f.number == 1 && f.wire == LEN) {
        let value = fields(dim.value)?.iter().find(|f| f.number == 1 && f.wire == 0).map(|f| varint(f.value, &mut 0)).transpose()?;
        sizes.push(value.map_or(-1, |v| v as i64));
    }
    Ok(sizes)
}

/// A model rewritten by [`free_spatial_dims`].
#[derive(Debug, Clone)]
pub struct FreedModel {
    pub bytes: Vec<u8>,
    /// The first 4-D input's shape as the file declared it (-1 where it was already free).
    pub declared_image_shape: [i64; 4],
}

/// `model` (an ONNX file's bytes) with every 4-D input's H and W (dimensions 2 and 3)
/// named `height` and `width`, the outputs' shapes left to inference, and the
/// stored intermediate shapes dropped.
pub fn free_spatial_dims(model: &[u8]) -> Result<FreedModel, ShapeRewriteError> {
    let mut graphs = 0;
    let mut images = 0;
    let mut declared = None;
    let out = rewrite_fields(model, |n, graph| {
        if n != 7 {
            return Ok(None);
        }
        graphs += 1;
        Ok(Some(Some(rewrite_fields(graph, |n, v| match n {
            11 => {
                let mut four_d = false;
                let rewritten = with_tensor_shape(v, &mut |shape| {
                    if dim_count(shape)? == 4 {
                        four_d = true;
                        if declared.is_none() {
                            let d = dim_sizes(shape)?;
                            declared = Some([d[0], d[1], d[2], d[3]]);
                        }
                        Ok(Some(name_dims(shape, &[(2, "height"), (3, "width")])?))
                    } else {
                        Ok(Some(shape.to_vec()))
                    }
                })?;
                images += usize::from(four_d);
                Ok(Some(Some(rewritten)))
            }
            12 => Ok(Some(Some(with_tensor_shape(v, &mut |_| Ok(None))?))),
            13 => Ok(Some(None)),
            _ => Ok(None),
        })?)))
    })?;
    if graphs == 0 {
        return Err(ShapeRewriteError::NoGraph);
    }
    match declared {
        Some(declared_image_shape) if images > 0 => Ok(FreedModel { bytes: out, declared_image_shape }),
        _ => Err(ShapeRewriteError::NoImageInput),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::onnx_protobuf::put_varint;

    fn dim_value(v: u64) -> Vec<u8> {
        let mut d = Vec::new();
        put_varint(&mut d, 1 << 3);
        put_varint(&mut d, v);
        d
    }

    /// A model of one graph with input `images` [1, 3, 416, 416], an output [1, 10],
    /// a value_info entry, and a field the rewrite must not touch.
    fn model() -> Vec<u8> {
        let shape = |dims: &[u64]| {
            let mut s = Vec::new();
            for &d in dims {
                put_len(&mut s, 1, &dim_value(d));
            }
            s
        };
        let value_info = |name: &str, dims: &[u64]| {
            let mut tensor = Vec::new();
            put_varint(&mut tensor, 1 << 3);
            put_varint(&mut tensor, 1); // elem_type float
            put_len(&mut tensor, 2, &shape(dims));
            let mut ty = Vec::new();
            put_len(&mut ty, 1, &tensor);
            let mut vi = Vec::new();
            put_len(&mut vi, 1, name.as_bytes());
            put_len(&mut vi, 2, &ty);
            vi
        };
        let mut graph = Vec::new();
        put_len(&mut graph, 2, b"graph name");
        put_len(&mut graph, 11, &value_info("images", &[1, 3, 416, 416]));
        put_len(&mut graph, 12, &value_info("output", &[1, 10]));
        put_len(&mut graph, 13, &value_info("hidden", &[1, 8, 208, 208]));
        let mut m = Vec::new();
        put_varint(&mut m, 1 << 3);
        put_varint(&mut m, 7); // ir_version
        put_len(&mut m, 7, &graph);
        m
    }

    #[test]
    fn h_and_w_are_named_outputs_unshaped_and_value_info_dropped_the_rest_kept() {
        let freed = free_spatial_dims(&model()).unwrap();
        assert_eq!(freed.declared_image_shape, [1, 3, 416, 416]);
        let out = freed.bytes;
        let top = fields(&out).unwrap();
        assert_eq!(top[0].raw, &model()[..2], "ir_version copied as it was");
        let graph = fields(top[1].value).unwrap();
        assert_eq!(graph.iter().map(|f| f.number).collect::<Vec<_>>(), vec![2, 11, 12], "value_info dropped");
        assert_eq!(graph[0].value, b"graph name");
        // input → type → tensor → shape → dims
        let ty = &fields(graph[1].value).unwrap()[1];
        let tensor = &fields(ty.value).unwrap()[0];
        let shape = &fields(tensor.value).unwrap()[1];
        let dims: Vec<Vec<u8>> = fields(shape.value).unwrap().iter().map(|d| d.value.to_vec()).collect();
        assert_eq!(dims[0], dim_value(1));
        assert_eq!(dims[1], dim_value(3));
        let named = |d: &[u8]| {
            let f = fields(d).unwrap();
            assert_eq!((f[0].number, f[0].wire), (2, LEN));
            String::from_utf8(f[0].value.to_vec()).unwrap()
        };
        assert_eq!((named(&dims[2]), named(&dims[3])), ("height".to_string(), "width".to_string()));
        // output → type → tensor: elem_type kept, shape gone
        let ty = &fields(graph[2].value).unwrap()[1];
        let tensor = fields(fields(ty.value).unwrap()[0].value).unwrap();
        assert_eq!(tensor.iter().map(|f| f.number).collect::<Vec<_>>(), vec![1]);
    }

    #[test]
    fn what_is_not_an_image_model_is_refused() {
        assert_eq!(
            free_spatial_dims(&[0x0a, 0x05, 1]).unwrap_err(),
            ShapeRewriteError::Malformed(crate::onnx_protobuf::Malformed("field runs past its message"))
        );
        assert_eq!(free_spatial_dims(&[0x08, 0x07]).unwrap_err(), ShapeRewriteError::NoGraph);
        let mut m = Vec::new();
        put_len(&mut m, 7, b"");
        assert_eq!(free_spatial_dims(&m).unwrap_err(), ShapeRewriteError::NoImageInput);
    }
}
