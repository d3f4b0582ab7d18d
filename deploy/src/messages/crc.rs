//! CRC-8 SAE J1850 and its end-to-end use (AUTOSAR E2E profile 1 style).
//!
//! CRC-8 SAE J1850: polynomial `x⁸ + x⁴ + x³ + x² + 1` (0x1D), initial value 0xFF, input and
//! output not reflected, final XOR 0xFF; check value `crc("123456789") = 0x4B`. The CRC of a
//! frame (byte 0) covers the message's 16-bit data ID, low byte first then high byte (E2E
//! profile 1's data ID mode "both"), then payload bytes 1–7. The data ID of each message is its
//! PGN ([`super::MessageSpec::data_id`]).

/// Byte-wise lookup table of the polynomial 0x1D.
const TABLE: [u8; 256] = {
    let mut table = [0u8; 256];
    let mut i = 0;
    while i < 256 {
        let mut crc = i as u8;
        let mut bit = 0;
        while bit < 8 {
            crc = if crc & 0x80 != 0 { (crc << 1) ^ 0x1D } else { crc << 1 };
            bit += 1;
        }
        table[i] = crc;
        i += 1;
    }
    table
};

/// CRC-8 SAE J1850 of `bytes` (init 0xFF, final XOR 0xFF).
///
/// ```
/// use valveless_deploy::messages::crc8_sae_j1850;
/// assert_eq!(crc8_sae_j1850(b"123456789"), 0x4B);
/// ```
pub fn crc8_sae_j1850(bytes: &[u8]) -> u8 {
    !update(0xFF, bytes)
}

/// The CRC byte of a frame: CRC-8 SAE J1850 over `data_id` (low byte, high byte) and
/// `data[1..8]` (byte 0, the CRC itself, is left out).
pub fn e2e_crc(data_id: u16, data: &[u8; 8]) -> u8 {
    !update(update(0xFF, &data_id.to_le_bytes()), &data[1..])
}

/// Runs the CRC register over `bytes` (no final XOR).
fn update(mut crc: u8, bytes: &[u8]) -> u8 {
    for &byte in bytes {
        crc = TABLE[usize::from(crc ^ byte)];
    }
    crc
}
