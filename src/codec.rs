//! The compact encoding of checkpoints and of the broad phases' saved
//! states: postcard, serde's compact format, which keeps every float's
//! bits.

/// Decode `bytes` as one `T` with nothing left over.
pub fn decode_all<T: serde::de::DeserializeOwned>(bytes: &[u8]) -> Result<T, String> {
    match postcard::take_from_bytes(bytes) {
        Ok((value, [])) => Ok(value),
        Ok((_, rest)) => Err(format!("{} bytes left over after the state", rest.len())),
        Err(e) => Err(e.to_string()),
    }
}
