//! An exact walk of a JPEG's Huffman-coded data, for strict decoding: it decodes every symbol
//! of every block (no coefficient values, no pixels) and refuses data that no encoder writes.
//!
//! libjpeg warns about damage only where it runs into it: a code missing from its table, data
//! ending before the last block, or more than its read-ahead (some bytes) left over after it; a
//! run of 16 bytes overwritten or removed inside a scan goes unnoticed in about half the cases,
//! leaving garbage blocks (and, through the DC differences, a colour shift of every block after
//! them). This walk counts bits exactly and follows the DC coefficients, so it also finds:
//!
//! * a block whose run of zeros or coefficient index goes past its last coefficient (63, or the
//!   band's end in a progressive scan);
//! * a coefficient or DC difference wider than the sample precision allows (11 bits for a DC
//!   difference and 10 for an AC coefficient at 8 bits);
//! * a refinement symbol other than ±1 in a progressive scan;
//! * any whole byte left between a scan's (or restart interval's) last block and the marker
//!   after it, and data that ends before the last block;
//! * a restart marker out of sequence;
//! * a DC coefficient outside what samples of the precision give (±1024 at 8 bits, give or take
//!   a quantizer step): a damaged DC difference shifts every DC of its component after it.
//!
//! On the test pictures of `tests/strict_jpeg.rs` this raises the share of 16-byte runs
//! overwritten (removed) that are refused from 0.48 (0.52) with libjpeg's warnings to 0.87
//! (0.89). It found nothing in about 230 valid files (PIL, OpenCV, libjpeg, mozjpeg and `image`
//! encoders; baseline, progressive, restart intervals, every subsampling, sizes from 1×1).
//!
//! It walks Huffman-coded frames (`SOF0`, `SOF1`, `SOF2`); other frames (arithmetic coding,
//! lossless, hierarchical) and headers it cannot read are left to libjpeg, as are padding bits
//! (the spec asks for 1-bits; they are not checked). JPEG has no checksum: damage that still
//! decodes to consistent data (a run of bytes replaced by other valid codes of the same length)
//! cannot be found by any decoder.

use std::ops::Range;

use crate::jpeg_markers::MarkerSegment;
use crate::{MAX_IMAGE_PIXELS, MAX_IMAGE_SIDE};

/// Bytes of padding allowed between the last scan's data and EOI (cameras that pad; damage
/// that ends a scan early leaves far more).
const EOI_PADDING_MAX: usize = 16;

/// Largest number of components of a frame (libjpeg's `MAX_COMPONENTS`).
const MAX_COMPONENTS: usize = 10;

/// Largest number of blocks in an MCU (T.81 B.2.3).
const MAX_BLOCKS_PER_MCU: usize = 10;

/// Bits of a Huffman code looked up at once; longer codes are decoded length by length.
const LOOKUP_BITS: u32 = 9;

/// Checks the Huffman-coded data of every scan of a JPEG whose marker structure is
/// `segments` (from [`crate::jpeg_markers::jpeg_structure`]). `Err` says what is wrong and
/// where; `Ok` also when the frame is of a kind the walk does not read.
pub(crate) fn check_entropy_coded_data(
    bytes: &[u8],
    segments: &[MarkerSegment],
) -> Result<(), String> {
    let mut dc_tables: [Option<HuffmanTable>; 4] = Default::default();
    let mut ac_tables: [Option<HuffmanTable>; 4] = Default::default();
    let mut dc_quantizers: [Option<u16>; 4] = [None; 4];
    let mut frame: Option<Frame> = None;
    let mut restart_interval = 0usize;
    let mut scan_index = 0usize;
    for segment in segments {
        let payload = &bytes[segment.payload.clone()];
        match segment.marker {
            0xC4 => {
                let Some(tables) = parse_dht(payload) else {
                    return Ok(()); // A table libjpeg will refuse itself.
                };
                for (class, id, table) in tables {
                    let slot = if class == 0 {
                        &mut dc_tables
                    } else {
                        &mut ac_tables
                    };
                    slot[usize::from(id)] = Some(table);
                }
            }
            0xDB => {
                let Some(tables) = parse_dqt_dc(payload) else {
                    return Ok(());
                };
                for (id, q) in tables {
                    dc_quantizers[usize::from(id)] = Some(q);
                }
            }
            // A second frame header is libjpeg's to refuse.
            0xC0..=0xC2 if frame.is_none() => match Frame::parse(payload, segment.marker == 0xC2) {
                Some(f) => frame = Some(f),
                None => return Ok(()),
            },
            m if crate::jpeg_markers::is_sof(m) => return Ok(()), // Not Huffman-coded DCT.
            0xDD => match payload {
                [hi, lo] => restart_interval = usize::from(u16::from_be_bytes([*hi, *lo])),
                _ => return Ok(()),
            },
            0xDA => {
                scan_index += 1;
                let Some(frame) = frame.as_mut() else {
                    return Ok(());
                };
                let Some(scan) =
                    Scan::parse(payload, frame, &dc_tables, &ac_tables, &dc_quantizers)
                else {
                    return Ok(());
                };
                let mut walk = ScanWalk {
                    reader: BitReader::new(bytes, segment.scan_data.clone()),
                    frame,
                    scan: &scan,
                    restart_interval,
                    eob_run: 0,
                    dc_predictors: [0; 4],
                };
                walk.run().map_err(|e| {
                    format!(
                        "scan {scan_index} (entropy-coded data at bytes {}..{}): {e}",
                        segment.scan_data.start, segment.scan_data.end
                    )
                })?;
            }
            _ => {}
        }
    }
    Ok(())
}

/// A Huffman table: codes up to [`LOOKUP_BITS`] long by lookup, longer ones by length.
#[derive(Debug, Clone)]
struct HuffmanTable {
    /// For each [`LOOKUP_BITS`]-bit prefix: (code length, symbol), length 0 when longer.
    lookup: Vec<(u8, u8)>,
    /// Per code length `l` (index `l`): the largest code of that length, −1 when none.
    max_code: [i32; 17],
    /// Per code length: index in `symbols` of its first code, minus that code.
    offset: [i32; 17],
    /// The symbols in code order.
    symbols: Vec<u8>,
}

impl HuffmanTable {
    /// The canonical code of T.81 Annex C from the counts per length and the symbols; `None`
    /// when the counts overflow the code space.
    fn new(counts: &[u8; 16], symbols: &[u8]) -> Option<Self> {
        let mut max_code = [-1i32; 17];
        let mut offset = [0i32; 17];
        let mut lookup = vec![(0u8, 0u8); 1 << LOOKUP_BITS];
        let mut code = 0i32;
        let mut k = 0usize;
        for len in 1..=16u32 {
            let n = usize::from(counts[len as usize - 1]);
            offset[len as usize] = k as i32 - code;
            for _ in 0..n {
                if code >= 1 << len {
                    return None;
                }
                if len <= LOOKUP_BITS {
                    let spread = 1usize << (LOOKUP_BITS - len);
                    let first = (code as usize) << (LOOKUP_BITS - len);
                    for entry in &mut lookup[first..first + spread] {
                        *entry = (len as u8, symbols[k]);
                    }
                }
                code += 1;
                k += 1;
            }
            if n > 0 {
                max_code[len as usize] = code - 1;
            }
            code <<= 1;
        }
        Some(Self {
            lookup,
            max_code,
            offset,
            symbols: symbols.to_vec(),
        })
    }

    /// The symbol whose code starts the 16 bits `peek`, and the code's length.
    fn decode(&self, peek: u32) -> Option<(u32, u8)> {
        let (len, symbol) = self.lookup[(peek >> (16 - LOOKUP_BITS)) as usize];
        if len > 0 {
            return Some((u32::from(len), symbol));
        }
        for len in LOOKUP_BITS + 1..=16 {
            let code = (peek >> (16 - len)) as i32;
            if code <= self.max_code[len as usize] {
                let index = self.offset[len as usize] + code;
                return Some((len, *self.symbols.get(usize::try_from(index).ok()?)?));
            }
        }
        None
    }
}

/// The tables of a `DHT` segment: (class 0 DC / 1 AC, id, table); `None` when malformed.
fn parse_dht(mut p: &[u8]) -> Option<Vec<(u8, u8, HuffmanTable)>> {
    let mut out = Vec::new();
    while !p.is_empty() {
        let tc_th = *p.first()?;
        let (class, id) = (tc_th >> 4, tc_th & 15);
        if class > 1 || id > 3 {
            return None;
        }
        let counts: [u8; 16] = p.get(1..17)?.try_into().ok()?;
        let n: usize = counts.iter().map(|&c| usize::from(c)).sum();
        let symbols = p.get(17..17 + n)?;
        out.push((class, id, HuffmanTable::new(&counts, symbols)?));
        p = &p[17 + n..];
    }
    Some(out)
}

/// The DC quantizer (the first entry) of each table of a `DQT` segment: (id, quantizer);
/// `None` when malformed.
fn parse_dqt_dc(mut p: &[u8]) -> Option<Vec<(u8, u16)>> {
    let mut out = Vec::new();
    while !p.is_empty() {
        let pq_tq = *p.first()?;
        let (wide, id) = (pq_tq >> 4, pq_tq & 15);
        if wide > 1 || id > 3 {
            return None;
        }
        let len = if wide == 1 { 128 } else { 64 };
        let table = p.get(1..1 + len)?;
        let dc = if wide == 1 {
            u16::from_be_bytes([table[0], table[1]])
        } else {
            u16::from(table[0])
        };
        out.push((id, dc));
        p = &p[1 + len..];
    }
    Some(out)
}

/// A component of the frame.
#[derive(Debug, Clone)]
struct Component {
    /// Its identifier in `SOS`.
    id: u8,
    /// Its quantization table.
    quantizer_table: usize,
    /// Horizontal and vertical sampling factors.
    h: usize,
    v: usize,
    /// Its size in blocks (the blocks that hold image samples, T.81 A.1.1).
    blocks_wide: usize,
    blocks_high: usize,
    /// Progressive: per block (row-major), the zig-zag positions whose coefficient is nonzero
    /// after the scans so far (bit `k`), which tells refinement scans what to read.
    nonzero: Vec<u64>,
}

/// The frame header (`SOF0`, `SOF1`, `SOF2`).
#[derive(Debug, Clone)]
struct Frame {
    /// Sample precision in bits (8 or 12).
    precision: u32,
    progressive: bool,
    components: Vec<Component>,
    /// MCUs of an interleaved scan, across and down.
    mcus_wide: usize,
    mcus_high: usize,
}

impl Frame {
    fn parse(p: &[u8], progressive: bool) -> Option<Self> {
        let precision = u32::from(*p.first()?);
        let height = usize::from(u16::from_be_bytes([*p.get(1)?, *p.get(2)?]));
        let width = usize::from(u16::from_be_bytes([*p.get(3)?, *p.get(4)?]));
        let n = usize::from(*p.get(5)?);
        // Height 0 (a DNL marker) is refused by libjpeg-turbo itself; the size bounds were
        // checked on the same header before (they also bound the memory of `nonzero`).
        if !matches!(precision, 8 | 12)
            || height == 0
            || width == 0
            || !(1..=MAX_COMPONENTS).contains(&n)
            || width.max(height) > MAX_IMAGE_SIDE as usize
            || (width as u64) * (height as u64) > MAX_IMAGE_PIXELS
        {
            return None;
        }
        let mut raw = Vec::with_capacity(n);
        for c in 0..n {
            let q = p.get(6 + 3 * c..9 + 3 * c)?;
            let (h, v) = (usize::from(q[1] >> 4), usize::from(q[1] & 15));
            if !(1..=4).contains(&h) || !(1..=4).contains(&v) {
                return None;
            }
            raw.push((q[0], h, v, usize::from(q[2] & 3)));
        }
        let h_max = raw.iter().map(|c| c.1).max()?;
        let v_max = raw.iter().map(|c| c.2).max()?;
        let components = raw
            .into_iter()
            .map(|(id, h, v, quantizer_table)| {
                let blocks_wide = (width * h).div_ceil(h_max).div_ceil(8);
                let blocks_high = (height * v).div_ceil(v_max).div_ceil(8);
                Component {
                    id,
                    quantizer_table,
                    h,
                    v,
                    blocks_wide,
                    blocks_high,
                    nonzero: if progressive {
                        vec![0; blocks_wide * blocks_high]
                    } else {
                        Vec::new()
                    },
                }
            })
            .collect();
        Some(Self {
            precision,
            progressive,
            components,
            mcus_wide: width.div_ceil(8 * h_max),
            mcus_high: height.div_ceil(8 * v_max),
        })
    }
}

/// A component of a scan.
struct ScanComponent {
    /// Its index in the frame.
    index: usize,
    /// Its DC and AC Huffman tables, when the scan uses them.
    dc: Option<HuffmanTable>,
    ac: Option<HuffmanTable>,
    /// Its DC quantizer, when known.
    dc_quantizer: Option<u16>,
}

/// A scan header (`SOS`), resolved against the frame and the tables.
struct Scan {
    components: Vec<ScanComponent>,
    /// Spectral selection (zig-zag positions `start..=end`) and successive approximation.
    start: usize,
    end: usize,
    refinement: bool,
    /// Successive approximation: the bit position of a first scan's coefficients.
    shift: u32,
}

impl Scan {
    fn parse(
        p: &[u8],
        frame: &Frame,
        dc_tables: &[Option<HuffmanTable>; 4],
        ac_tables: &[Option<HuffmanTable>; 4],
        dc_quantizers: &[Option<u16>; 4],
    ) -> Option<Self> {
        let n = usize::from(*p.first()?);
        let tail = p.get(1 + 2 * n..4 + 2 * n)?;
        let (start, end) = (usize::from(tail[0]), usize::from(tail[1]));
        let (ah, al) = (tail[2] >> 4, u32::from(tail[2] & 15));
        if frame.progressive {
            // T.81 G.1.1.1.1: a DC scan (start 0, end 0) may interleave, an AC one may not.
            let dc = start == 0 && end == 0;
            let ac = (1..=63).contains(&start) && (start..=63).contains(&end) && n == 1;
            if !(dc || ac) {
                return None;
            }
        } else if start != 0 || end != 63 || ah != 0 || al != 0 {
            return None; // libjpeg warns (refused in strict decoding).
        }
        let uses_dc = start == 0 && ah == 0;
        let uses_ac = end > 0;
        let mut components = Vec::with_capacity(n);
        for c in 0..n {
            let q = p.get(1 + 2 * c..3 + 2 * c)?;
            let index = frame.components.iter().position(|fc| fc.id == q[0])?;
            let (td, ta) = (usize::from(q[1] >> 4), usize::from(q[1] & 15));
            let dc = if uses_dc {
                Some(dc_tables.get(td)?.clone()?)
            } else {
                None
            };
            let ac = if uses_ac {
                Some(ac_tables.get(ta)?.clone()?)
            } else {
                None
            };
            let dc_quantizer = dc_quantizers[frame.components[index].quantizer_table];
            components.push(ScanComponent {
                index,
                dc,
                ac,
                dc_quantizer,
            });
        }
        let blocks: usize = components
            .iter()
            .map(|c| frame.components[c.index].h * frame.components[c.index].v)
            .sum();
        if n == 0 || n > 4 || (n > 1 && blocks > MAX_BLOCKS_PER_MCU) {
            return None;
        }
        Some(Self {
            components,
            start,
            end,
            refinement: ah != 0,
            shift: al,
        })
    }
}

/// Reads the entropy-coded data of a scan bit by bit: stuffed `FF 00` gives `FF`; a marker
/// (`FF` followed by anything else) ends the data until [`BitReader::restart`] passes it.
struct BitReader<'a> {
    bytes: &'a [u8],
    /// The next byte to load, and the end of the scan's data (the marker after it).
    pos: usize,
    end: usize,
    /// Loaded bits, the last `count` of them not yet consumed.
    acc: u64,
    count: u32,
    /// Whether `pos` is at a marker (or the end).
    at_marker: bool,
}

impl<'a> BitReader<'a> {
    fn new(bytes: &'a [u8], data: Range<usize>) -> Self {
        Self {
            bytes,
            pos: data.start,
            end: data.end,
            acc: 0,
            count: 0,
            at_marker: false,
        }
    }

    fn fill(&mut self) {
        while self.count <= 56 && !self.at_marker {
            if self.pos >= self.end {
                self.at_marker = true;
                break;
            }
            let b = self.bytes[self.pos];
            if b == 0xFF {
                match self.bytes.get(self.pos + 1) {
                    Some(0x00) => {
                        self.pos += 2;
                    }
                    _ => {
                        self.at_marker = true;
                        break;
                    }
                }
            } else {
                self.pos += 1;
            }
            self.acc = (self.acc << 8) | u64::from(b);
            self.count += 8;
        }
    }

    /// The next 16 bits (zeros past the data's end), not consumed.
    fn peek16(&mut self) -> u32 {
        if self.count < 16 {
            self.fill();
        }
        let bits = if self.count >= 16 {
            self.acc >> (self.count - 16)
        } else {
            self.acc << (16 - self.count)
        };
        (bits & 0xFFFF) as u32
    }

    /// Consumes `n` bits; `Err` when the data ends first.
    fn consume(&mut self, n: u32) -> Result<(), String> {
        if n > self.count {
            self.fill();
            if n > self.count {
                return Err(format!(
                    "the data ends (at byte {}) inside this block",
                    self.pos
                ));
            }
        }
        self.count -= n;
        Ok(())
    }

    /// The next `n` (≤ 16) bits as a number.
    fn bits(&mut self, n: u32) -> Result<u32, String> {
        if n == 0 {
            return Ok(0);
        }
        let v = self.peek16() >> (16 - n);
        self.consume(n)?;
        Ok(v)
    }

    /// Decodes one symbol with `table`.
    fn symbol(&mut self, table: &HuffmanTable) -> Result<u8, String> {
        let peek = self.peek16();
        let (len, symbol) = table.decode(peek).ok_or_else(|| {
            format!(
                "a code missing from the Huffman table near byte {}",
                self.near()
            )
        })?;
        self.consume(len)?;
        Ok(symbol)
    }

    /// About where the next unread bit is (the byte offset in the file).
    fn near(&self) -> usize {
        self.pos.saturating_sub(self.count as usize / 8)
    }

    /// Bytes of data left after the bits consumed so far (the partial byte's padding aside),
    /// up to the next marker; `Err` names the first as extraneous.
    fn check_nothing_left(&mut self, after: &str) -> Result<(), String> {
        self.check_at_most_left(after, false)
    }

    /// [`Self::check_nothing_left`]; `padding_before_eoi`: up to [`EOI_PADDING_MAX`] bytes are
    /// allowed when the next marker is EOI (padding some cameras write after the last scan).
    fn check_at_most_left(&mut self, after: &str, padding_before_eoi: bool) -> Result<(), String> {
        let loaded = self.count as usize / 8; // Whole bytes loaded, not consumed.
        let mut ahead = 0usize;
        let mut i = self.pos;
        while i < self.end {
            if self.bytes[i] == 0xFF {
                if self.bytes.get(i + 1) == Some(&0x00) {
                    ahead += 1;
                    i += 2;
                    continue;
                }
                break;
            }
            ahead += 1;
            i += 1;
        }
        let left = loaded + ahead;
        // The marker that ends the data (the scan's range stops at its first 0xFF).
        let next_marker = self
            .bytes
            .get(i..)
            .and_then(|rest| rest.iter().copied().find(|&b| b != 0xFF));
        let allowed = if padding_before_eoi && next_marker == Some(0xD9) {
            EOI_PADDING_MAX
        } else {
            0
        };
        if left > allowed {
            return Err(format!(
                "{left} bytes of data after the last block {after} (at byte {})",
                self.near()
            ));
        }
        self.pos = i;
        self.acc = 0;
        self.count = 0;
        Ok(())
    }

    /// Ends a restart interval: nothing left but padding, then the marker `RSTn` with `n =
    /// expected`, passed.
    fn restart(&mut self, expected: u8) -> Result<(), String> {
        self.check_nothing_left(&format!(
            "of restart interval {expected} (mod 8), before its marker"
        ))?;
        let mut i = self.pos;
        while i < self.end && self.bytes[i] == 0xFF {
            i += 1;
        }
        let found = self.bytes.get(i).copied();
        if i >= self.end || found != Some(0xD0 + expected) {
            return Err(match found.filter(|_| i < self.end) {
                Some(m) => format!(
                    "found marker FF {m:02X} instead of RST{expected} at byte {}",
                    i - 1
                ),
                None => format!(
                    "the data ends (at byte {}) where marker RST{expected} belongs",
                    self.pos
                ),
            });
        }
        self.pos = i + 1;
        self.at_marker = false;
        Ok(())
    }

    /// Ends the scan: nothing left but padding and restart markers.
    fn finish(&mut self) -> Result<(), String> {
        loop {
            self.check_at_most_left("of the scan", true)?;
            // A restart marker after the last interval (some encoders write one): pass it.
            let mut i = self.pos;
            while i < self.end && self.bytes[i] == 0xFF {
                i += 1;
            }
            if i >= self.end {
                return Ok(());
            }
            self.pos = i + 1;
            self.at_marker = false;
        }
    }
}

/// The walk of one scan.
struct ScanWalk<'a, 'f> {
    reader: BitReader<'a>,
    frame: &'f mut Frame,
    scan: &'f Scan,
    restart_interval: usize,
    /// Progressive AC: blocks left in the current end-of-band run.
    eob_run: u32,
    /// Per scan component, the DC coefficient of its last block (in units of the quantizer and
    /// of the scan's shift); reset at each restart.
    dc_predictors: [i64; 4],
}

impl ScanWalk<'_, '_> {
    fn run(&mut self) -> Result<(), String> {
        let interleaved = self.scan.components.len() > 1;
        let (mcus_wide, mcus_high) = if interleaved {
            (self.frame.mcus_wide, self.frame.mcus_high)
        } else {
            let c = &self.frame.components[self.scan.components[0].index];
            (c.blocks_wide, c.blocks_high)
        };
        let mcus = mcus_wide * mcus_high;
        let mut restarts = 0u8;
        for mcu in 0..mcus {
            if self.restart_interval > 0 && mcu > 0 && mcu % self.restart_interval == 0 {
                self.reader.restart(restarts)?;
                restarts = (restarts + 1) % 8;
                self.eob_run = 0;
                self.dc_predictors = [0; 4];
            }
            let (mx, my) = (mcu % mcus_wide, mcu / mcus_wide);
            let at = |e: String| format!("MCU {} of {mcus}: {e}", mcu + 1);
            if interleaved {
                for s in 0..self.scan.components.len() {
                    let ci = self.scan.components[s].index;
                    let (h, v) = (self.frame.components[ci].h, self.frame.components[ci].v);
                    for by in 0..v {
                        for bx in 0..h {
                            self.block(s, mx * h + bx, my * v + by).map_err(at)?;
                        }
                    }
                }
            } else {
                self.block(0, mx, my).map_err(at)?;
            }
        }
        self.reader.finish()
    }

    /// One block of scan component `s` at block column `bx`, row `by` of its component.
    fn block(&mut self, s: usize, bx: usize, by: usize) -> Result<(), String> {
        let scan = self.scan;
        let sc = &scan.components[s];
        let precision = self.frame.precision;
        let component = &mut self.frame.components[sc.index];
        // Blocks of an interleaved scan's MCU may lie past the image (padding): walked, not
        // tracked.
        let index = (bx < component.blocks_wide && by < component.blocks_high)
            .then(|| by * component.blocks_wide + bx);
        if scan.start == 0 {
            if scan.refinement {
                return self.reader.bits(1).map(|_| ());
            }
            let table = sc.dc.as_ref().ok_or("no DC table")?;
            let size = u32::from(self.reader.symbol(table)?);
            if size > precision + 3 {
                return Err(format!(
                    "a DC difference of {size} bits (at most {} at {precision}-bit precision)",
                    precision + 3
                ));
            }
            let difference = extend(self.reader.bits(size)?, size);
            let predictor = &mut self.dc_predictors[s];
            *predictor = predictor.saturating_add(i64::from(difference));
            if let Some(q) = sc.dc_quantizer.filter(|&q| q > 0) {
                check_dc_range(*predictor, q, scan.shift, precision, component.id)?;
            }
            if !self.frame.progressive {
                let table = sc.ac.as_ref().ok_or("no AC table")?;
                first_ac(&mut self.reader, table, 1, 63, precision, None)?;
            }
            return Ok(());
        }
        let table = sc.ac.as_ref().ok_or("no AC table")?;
        let nonzero = match index {
            Some(i) => &mut component.nonzero[i],
            None => return Err("an AC block outside the component".into()),
        };
        if scan.refinement {
            refine_ac(&mut self.reader, table, scan, nonzero, &mut self.eob_run)
        } else {
            let progressive = Some((nonzero, &mut self.eob_run));
            first_ac(
                &mut self.reader,
                table,
                scan.start,
                scan.end,
                precision,
                progressive,
            )
        }
    }
}

/// The AC coefficients `start..=end` (zig-zag positions) of a block coded once: a sequential
/// block (`1..=63`, `progressive` `None`: a zero run short of 15 ends the block) or a block of a
/// progressive first AC scan (T.81 G.1.2.2; `progressive` holds the block's nonzero positions,
/// marked here, and the end-of-band run, which it starts or uses up).
fn first_ac(
    reader: &mut BitReader<'_>,
    table: &HuffmanTable,
    start: usize,
    end: usize,
    precision: u32,
    mut progressive: Option<(&mut u64, &mut u32)>,
) -> Result<(), String> {
    if let Some((_, eob_run)) = progressive.as_mut() {
        if **eob_run > 0 {
            **eob_run -= 1;
            return Ok(());
        }
    }
    let mut k = start;
    while k <= end {
        let rs = reader.symbol(table)?;
        let (run, size) = (usize::from(rs >> 4), u32::from(rs & 15));
        if size == 0 {
            if run < 15 {
                if let Some((_, eob_run)) = progressive.as_mut() {
                    **eob_run = (1 << run) - 1 + reader.bits(run as u32)?;
                }
                return Ok(()); // End of block (of band).
            }
            if k + 16 > end + 1 {
                return Err(past_end(k + 15, end));
            }
            k += 16;
            continue;
        }
        k += run;
        if k > end {
            return Err(past_end(k, end));
        }
        check_ac_size(size, precision)?;
        reader.bits(size)?;
        if let Some((nonzero, _)) = progressive.as_mut() {
            **nonzero |= 1 << k;
        }
        k += 1;
    }
    Ok(())
}

/// A progressive AC refinement scan's block (T.81 G.1.2.3): a correction bit for each
/// coefficient already nonzero, new coefficients of ±1.
fn refine_ac(
    reader: &mut BitReader<'_>,
    table: &HuffmanTable,
    scan: &Scan,
    nonzero: &mut u64,
    eob_run: &mut u32,
) -> Result<(), String> {
    let is_nonzero = |nz: u64, k: usize| nz & (1 << k) != 0;
    let mut k = scan.start;
    if *eob_run == 0 {
        while k <= scan.end {
            let rs = reader.symbol(table)?;
            let (mut run, size) = (i32::from(rs >> 4), u32::from(rs & 15));
            if size > 1 {
                return Err(format!(
                    "a refinement coefficient of {size} bits (only ±1 is possible)"
                ));
            }
            if size == 1 {
                reader.bits(1)?; // Its sign.
            } else if run != 15 {
                *eob_run = (1 << run) + reader.bits(run as u32)?;
                break;
            }
            // Pass `run` zero coefficients (correcting the nonzero ones on the way); a new
            // coefficient goes at the zero after them.
            loop {
                if k > scan.end {
                    if size == 1 {
                        return Err(past_end(k, scan.end));
                    }
                    break;
                }
                if is_nonzero(*nonzero, k) {
                    reader.bits(1)?;
                } else {
                    run -= 1;
                    if run < 0 {
                        break;
                    }
                }
                k += 1;
            }
            if size == 1 {
                *nonzero |= 1 << k;
            }
            k += 1;
        }
    }
    if *eob_run > 0 {
        while k <= scan.end {
            if is_nonzero(*nonzero, k) {
                reader.bits(1)?;
            }
            k += 1;
        }
        *eob_run -= 1;
    }
    Ok(())
}

/// The signed value of `size` bits `bits` (T.81 F.2.2.1, `EXTEND`).
fn extend(bits: u32, size: u32) -> i32 {
    if size == 0 {
        return 0;
    }
    let v = bits as i32;
    if v < 1 << (size - 1) {
        v - (1 << size) + 1
    } else {
        v
    }
}

/// A block's DC coefficient (`dc` × `quantizer`, × 2^`shift` in a progressive first scan) must
/// be that of samples in range: 8 × (mean − 2^(precision−1)), within ±2^(precision+2), give or
/// take one quantizer step of rounding. A DC difference damaged upstream shifts every DC after
/// it, which this catches once a block is pushed out of range.
fn check_dc_range(
    dc: i64,
    quantizer: u16,
    shift: u32,
    precision: u32,
    id: u8,
) -> Result<(), String> {
    let step = i64::from(quantizer) << shift;
    let value = dc.saturating_mul(step);
    let bound = (1i64 << (precision + 2)) + step;
    if value.abs() > bound {
        return Err(format!(
            "a DC coefficient of {value} in component {id}, outside the ±{} that {precision}-bit \
             samples give (the DC differences before it are damaged)",
            1i64 << (precision + 2)
        ));
    }
    Ok(())
}

fn check_ac_size(size: u32, precision: u32) -> Result<(), String> {
    if size > precision + 2 {
        return Err(format!(
            "an AC coefficient of {size} bits (at most {} at {precision}-bit precision)",
            precision + 2
        ));
    }
    Ok(())
}

fn past_end(k: usize, last: usize) -> String {
    format!("a coefficient at zig-zag position {k}, past the block's last ({last})")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The DC luminance table of T.81 K.3 (Table K.3).
    fn dc_luminance() -> HuffmanTable {
        let counts = [0, 1, 5, 1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0, 0, 0];
        HuffmanTable::new(&counts, &[0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11]).unwrap()
    }

    #[test]
    fn huffman_codes_decode_by_lookup_and_by_length() {
        let t = dc_luminance();
        // Codes of Table K.3, left-aligned in 16 bits: 00 → 0, 010 → 1, 1110 → 6, 111111110 → 11.
        assert_eq!(t.decode(0b00 << 14), Some((2, 0)));
        assert_eq!(t.decode(0b010 << 13), Some((3, 1)));
        assert_eq!(t.decode(0b1110 << 12), Some((4, 6)));
        assert_eq!(t.decode(0b1_1111_1110 << 7), Some((9, 11)));
        // The all-ones prefix is no code.
        assert_eq!(t.decode(0xFFFF), None);
        // A table with a code longer than the lookup: nine codes of length 1..9 then one of 12.
        let mut counts = [0u8; 16];
        counts[..9].fill(1);
        counts[11] = 1;
        let long = HuffmanTable::new(&counts, &[0, 1, 2, 3, 4, 5, 6, 7, 8, 9]).unwrap();
        assert_eq!(long.decode(0b1111_1111_1000_0000), Some((12, 9)));
        assert_eq!(long.decode(0b1111_1111_1001_0000), None);
        // More codes than a length holds: refused.
        let mut overfull = [0u8; 16];
        overfull[0] = 3;
        assert!(HuffmanTable::new(&overfull, &[0, 1, 2]).is_none());
    }

    #[test]
    fn extend_gives_signed_values() {
        assert_eq!(extend(0, 0), 0);
        assert_eq!(extend(0, 1), -1);
        assert_eq!(extend(1, 1), 1);
        assert_eq!(extend(0b000, 3), -7);
        assert_eq!(extend(0b011, 3), -4);
        assert_eq!(extend(0b100, 3), 4);
        assert_eq!(extend(0b111, 3), 7);
    }

    #[test]
    fn dc_range_allows_a_quantizer_step_of_rounding() {
        // 8 bits: ±1024, plus one step (q = 16: ±1040).
        assert!(check_dc_range(65, 16, 0, 8, 1).is_ok());
        assert!(check_dc_range(-65, 16, 0, 8, 1).is_ok());
        assert!(check_dc_range(66, 16, 0, 8, 1).is_err());
        // Successive approximation: the coded DC is shifted by Al.
        assert!(check_dc_range(32, 16, 1, 8, 1).is_ok());
        assert!(check_dc_range(34, 16, 1, 8, 1).is_err());
        assert!(check_dc_range(i64::MAX, u16::MAX, 15, 12, 1).is_err());
    }
}
