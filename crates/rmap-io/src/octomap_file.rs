//! OctoMap's own map files, `.bt` (binary, maximum likelihood) and `.ot` (full log-odds),
//! as bytes ↔ [`OctomapTree`], a plain pre-order node list.
//!
//! Follows OctoMap 1.9's `AbstractOcTree::read/write` (`.ot`), `AbstractOccupancyOcTree::
//! readBinary/writeBinaryConst` (`.bt`), `OcTreeBaseImpl::readData/writeData` and
//! `OccupancyOcTreeBase::readBinaryData/writeBinaryData`, byte for byte. The tree has 16
//! levels below the root; child `i` of a node holds bit 0 of `i` in x, bit 1 in y, bit 2 in z.

use crate::error::{Error, Location, Result};

/// First line of a `.ot` file.
pub const OT_HEADER: &str = "# Octomap OcTree file";
/// First line of a `.bt` file.
pub const BT_HEADER: &str = "# Octomap OcTree binary file";
/// Levels below OctoMap's root (16-bit keys).
pub const OCTOMAP_DEPTH: u32 = 16;
/// OctoMap's key of the cell at the origin: keys run `0..65536`, coordinate `0` at 32768.
pub const OCTOMAP_KEY_OFFSET: i32 = 32768;

const COMMENT_LINE: &str =
    "# (feel free to add / change comments, but leave the first line as it is!)";

/// The two layouts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OctomapFormat {
    /// `.bt`: two bytes of 2-bit child codes per inner node.
    Binary,
    /// `.ot`: each node's `float` log-odds (and colour), then a byte of child bits.
    Full,
}

impl OctomapFormat {
    /// The format of a file name ending in `.bt` or `.ot` (any case).
    pub fn from_path(path: &std::path::Path) -> Option<Self> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        match ext.as_str() {
            "bt" => Some(OctomapFormat::Binary),
            "ot" => Some(OctomapFormat::Full),
            _ => None,
        }
    }

    /// True when `path` names an OctoMap file: by extension, or by its first bytes (both
    /// headers start `# Octomap OcTree`), so a map under another name is still told apart.
    /// A pipe or device is told by its name alone: nothing is read from it.
    pub fn is_octomap_file(path: &std::path::Path) -> bool {
        if OctomapFormat::from_path(path).is_some() {
            return true;
        }
        // A regular file's first bytes only (`file_head`: a pipe's would be lost).
        crate::file_head(path, 16).is_some_and(|head| OctomapFormat::is_octomap_header(&head))
    }

    /// True when `head`, a file's first bytes, starts like an OctoMap file: at least the 16
    /// bytes `# Octomap OcTre` that both headers start with.
    ///
    /// ```
    /// use rmap_io::OctomapFormat;
    /// assert!(OctomapFormat::is_octomap_header(b"# Octomap OcTree binary file\n"));
    /// assert!(OctomapFormat::is_octomap_header(b"# Octomap OcTree file\n"));
    /// assert!(!OctomapFormat::is_octomap_header(b"# Octomap"));
    /// assert!(!OctomapFormat::is_octomap_header(b"1.0 2.0 3.0\n"));
    /// ```
    pub fn is_octomap_header(head: &[u8]) -> bool {
        head.get(..16).is_some_and(|h| OT_HEADER.as_bytes().starts_with(h))
    }
}

/// The tree types rmap reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OctomapTreeId {
    /// `OcTree`: log-odds only.
    OcTree,
    /// `ColorOcTree`: log-odds and an RGB colour per node.
    ColorOcTree,
}

impl OctomapTreeId {
    /// The id as the header spells it.
    pub fn as_str(self) -> &'static str {
        match self {
            OctomapTreeId::OcTree => "OcTree",
            OctomapTreeId::ColorOcTree => "ColorOcTree",
        }
    }
}

/// One node: its log-odds and which of its 8 children exist (bit `i` = child `i`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OctomapNode {
    /// Log-odds (an inner node: the maximum of its children's).
    pub log_odds: f32,
    /// Child bits.
    pub children: u8,
}

/// An OctoMap tree: the nodes in pre-order (children in index order), root first.
#[derive(Debug, Clone, PartialEq)]
pub struct OctomapTree {
    /// The tree type.
    pub id: OctomapTreeId,
    /// Leaf edge in metres.
    pub resolution: f64,
    /// Pre-order; empty for an empty tree.
    pub nodes: Vec<OctomapNode>,
    /// RGB per node, parallel to `nodes`, for a `ColorOcTree` read from `.ot`; else empty.
    pub colors: Vec<[u8; 3]>,
}

/// OctoMap's `logodds` of a probability, in `f32` as it stores it.
fn logodds(p: f64) -> f32 {
    (p / (1.0 - p)).ln() as f32
}

/// OctoMap's default clamping bounds in log-odds (the values a `.bt` leaf gets on reading).
pub fn default_clamping() -> (f32, f32) {
    (logodds(0.1192), logodds(0.971))
}

/// Counts of a tree's nodes.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct OctomapCounts {
    /// All nodes.
    pub nodes: usize,
    /// Nodes with children.
    pub inner: usize,
    /// Leaves at or above the threshold.
    pub occupied_leaves: usize,
    /// Leaves below it.
    pub free_leaves: usize,
    /// Deepest level holding a node (0 = root only).
    pub depth: u32,
    /// Minimum and maximum OctoMap key of the leaves' cells per axis, if any.
    pub key_bounds: Option<([u32; 3], [u32; 3])>,
}

/// A leaf of the tree: the OctoMap key of its minimum cell, its level (0 = finest) and value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OctomapLeaf {
    /// Minimum cell's key per axis (`0..65536`).
    pub key: [u32; 3],
    /// `16 − depth`: the leaf covers `2^level` cells per axis.
    pub level: u32,
    /// Log-odds.
    pub log_odds: f32,
    /// Index of the node in [`OctomapTree::nodes`].
    pub index: usize,
}

impl OctomapTree {
    /// An empty tree.
    pub fn new(id: OctomapTreeId, resolution: f64) -> Self {
        OctomapTree { id, resolution, nodes: Vec::new(), colors: Vec::new() }
    }

    /// Visit every leaf in pre-order.
    pub fn for_each_leaf(&self, mut visit: impl FnMut(OctomapLeaf)) {
        // (remaining children bits, key, depth) per open inner node.
        let mut stack: Vec<(u8, [u32; 3], u32)> = Vec::with_capacity(17);
        let mut key = [0u32; 3];
        let mut depth = 0u32;
        for (i, n) in self.nodes.iter().enumerate() {
            if i > 0 {
                // The next child of the innermost open node.
                loop {
                    let Some(top) = stack.last_mut() else { return };
                    if top.0 == 0 {
                        stack.pop();
                        continue;
                    }
                    let c = top.0.trailing_zeros();
                    top.0 &= top.0 - 1;
                    depth = top.2 + 1;
                    let half = 1u32 << (OCTOMAP_DEPTH - depth);
                    key = [0, 1, 2].map(|a| top.1[a] + if c >> a & 1 == 1 { half } else { 0 });
                    break;
                }
            }
            if n.children == 0 {
                visit(OctomapLeaf {
                    key,
                    level: OCTOMAP_DEPTH - depth,
                    log_odds: n.log_odds,
                    index: i,
                });
            } else {
                stack.push((n.children, key, depth));
            }
        }
    }

    /// Node counts, leaves split at log-odds `threshold` (OctoMap's `isNodeOccupied`: `≥`).
    pub fn counts(&self, threshold: f32) -> OctomapCounts {
        let mut c = OctomapCounts { nodes: self.nodes.len(), ..Default::default() };
        c.inner = self.nodes.iter().filter(|n| n.children != 0).count();
        let mut lo = [u32::MAX; 3];
        let mut hi = [0u32; 3];
        self.for_each_leaf(|l| {
            if l.log_odds >= threshold {
                c.occupied_leaves += 1
            } else {
                c.free_leaves += 1
            }
            c.depth = c.depth.max(OCTOMAP_DEPTH - l.level);
            for a in 0..3 {
                lo[a] = lo[a].min(l.key[a]);
                hi[a] = hi[a].max(l.key[a] + (1 << l.level) - 1);
            }
        });
        if !self.nodes.is_empty() {
            c.key_bounds = Some((lo, hi));
        }
        c
    }

    /// OctoMap's `toMaxLikelihood`: every node to `max` when `≥ threshold`, else `min`.
    pub fn to_max_likelihood(&mut self, min: f32, max: f32, threshold: f32) {
        for n in &mut self.nodes {
            n.log_odds = if n.log_odds >= threshold { max } else { min };
        }
    }

    /// OctoMap's `prune()`: from depth 15 up to depth 1, collapse every node whose 8 children
    /// are leaves of one value (colour ignored, the first child's kept) — and stop at the
    /// first depth where nothing collapses, as OctoMap does.
    pub fn prune(&mut self) {
        for depth in (1..OCTOMAP_DEPTH).rev() {
            if !self.prune_depth(depth) {
                break;
            }
        }
    }

    /// One pass of [`OctomapTree::prune`] at `depth`; whether anything collapsed.
    fn prune_depth(&mut self, target: u32) -> bool {
        let color = !self.colors.is_empty();
        let mut out: Vec<OctomapNode> = Vec::with_capacity(self.nodes.len());
        let mut out_colors: Vec<[u8; 3]> = Vec::new();
        let mut pruned = false;
        let mut stack: Vec<u8> = Vec::with_capacity(17);
        let mut i = 0;
        while i < self.nodes.len() {
            // Depth of node i: the number of open ancestors.
            while stack.last() == Some(&0) {
                stack.pop();
            }
            if let Some(top) = stack.last_mut() {
                *top -= 1;
            }
            let depth = stack.len() as u32;
            let n = self.nodes[i];
            let kids = self.nodes.get(i + 1..i + 9);
            let collapsible = depth == target
                && n.children == 0xff
                && kids.is_some_and(|k| {
                    k.iter().all(|c| c.children == 0 && c.log_odds == k[0].log_odds)
                });
            if collapsible {
                out.push(OctomapNode { log_odds: self.nodes[i + 1].log_odds, children: 0 });
                if color {
                    out_colors.push(self.colors[i + 1]);
                }
                pruned = true;
                i += 9;
                continue;
            }
            out.push(n);
            if color {
                out_colors.push(self.colors[i]);
            }
            if n.children != 0 {
                stack.push(n.children.count_ones() as u8);
            }
            i += 1;
        }
        if pruned {
            self.nodes = out;
            if color {
                self.colors = out_colors;
            }
        }
        pruned
    }

    /// The header OctoMap writes before the body.
    fn header(&self, first: &str) -> String {
        format!(
            "{first}\n{COMMENT_LINE}\n#\nid {}\nsize {}\nres {}\ndata\n",
            self.id.as_str(),
            self.nodes.len(),
            cpp_double(self.resolution)
        )
    }

    /// The `.ot` bytes, as OctoMap's `AbstractOcTree::write` writes this tree.
    pub fn write_ot(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(self.header(OT_HEADER).as_bytes());
        let color = self.id == OctomapTreeId::ColorOcTree;
        out.reserve(self.nodes.len() * if color { 8 } else { 5 });
        for (i, n) in self.nodes.iter().enumerate() {
            out.extend_from_slice(&n.log_odds.to_le_bytes());
            if color {
                out.extend_from_slice(&self.colors.get(i).copied().unwrap_or([255; 3]));
            }
            out.push(n.children);
        }
    }

    /// The `.bt` bytes, as OctoMap's `writeBinaryConst` writes this tree as it is (leaves
    /// `≥ threshold` occupied). OctoMap's `writeBinary` is [`OctomapTree::to_max_likelihood`]
    /// and [`OctomapTree::prune`] first.
    pub fn write_bt(&self, threshold: f32, out: &mut Vec<u8>) {
        out.extend_from_slice(self.header(BT_HEADER).as_bytes());
        if self.nodes.is_empty() {
            return;
        }
        out.reserve(self.nodes.len() / 4 + 2);
        self.write_bt_node(0, threshold, out);
    }

    /// Write node `i`'s two code bytes and its inner children's below; returns the index
    /// after its subtree.
    fn write_bt_node(&self, i: usize, threshold: f32, out: &mut Vec<u8>) -> usize {
        let at = out.len();
        out.extend_from_slice(&[0, 0]);
        let mut codes = 0u16;
        let mut next = i + 1;
        for c in 0..8 {
            if self.nodes[i].children >> c & 1 == 0 {
                continue;
            }
            let child = self.nodes[next];
            let code: u16 = if child.children != 0 {
                next = self.write_bt_node(next, threshold, out);
                0b11
            } else {
                next += 1;
                if child.log_odds >= threshold { 0b10 } else { 0b01 }
            };
            // OctoMap's pairs are (bit 2c, bit 2c+1): "10" free sets bit 2c, "01" occupied
            // sets bit 2c+1, "11" has children.
            codes |= code << (2 * c);
        }
        out[at] = (codes & 0xff) as u8;
        out[at + 1] = (codes >> 8) as u8;
        next
    }
}

/// A double as C++'s `ostream << double` prints it by default (`%g`, 6 significant digits).
pub fn cpp_double(x: f64) -> String {
    if x == 0.0 {
        return "0".into();
    }
    if !x.is_finite() {
        return if x.is_nan() {
            "nan".into()
        } else if x > 0.0 {
            "inf".into()
        } else {
            "-inf".into()
        };
    }
    let sci = format!("{x:.5e}");
    let (mant, exp) = sci.split_once('e').unwrap_or((&sci, "0"));
    let exp: i32 = exp.parse().unwrap_or(0);
    let trim = |s: &str| -> String {
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s.to_string()
        }
    };
    if !(-4..6).contains(&exp) {
        let sign = if exp < 0 { '-' } else { '+' };
        format!("{}e{sign}{:02}", trim(mant), exp.abs())
    } else {
        trim(&format!("{x:.*}", (5 - exp) as usize))
    }
}

/// Byte cursor with offset-naming errors.
struct Bytes<'a> {
    b: &'a [u8],
    pos: usize,
    name: &'a str,
}

impl<'a> Bytes<'a> {
    fn err(&self, at: usize, msg: impl Into<String>) -> Error {
        Error::invalid(self.name, Location::Byte(at as u64), msg)
    }

    fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8]> {
        if self.b.len() - self.pos < n {
            return Err(self.err(
                self.pos,
                format!("truncated: {what} needs {n} bytes, {} left", self.b.len() - self.pos),
            ));
        }
        let s = &self.b[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    fn skip_ws(&mut self) {
        while self.pos < self.b.len() && self.b[self.pos].is_ascii_whitespace() {
            self.pos += 1;
        }
    }

    /// The next whitespace-delimited token (`istream >> string`), and its offset.
    fn token(&mut self) -> Option<(&'a [u8], usize)> {
        self.skip_ws();
        let start = self.pos;
        while self.pos < self.b.len() && !self.b[self.pos].is_ascii_whitespace() {
            self.pos += 1;
        }
        (self.pos > start).then(|| (&self.b[start..self.pos], start))
    }

    fn skip_line(&mut self) {
        while self.pos < self.b.len() {
            self.pos += 1;
            if self.b[self.pos - 1] == b'\n' {
                break;
            }
        }
    }
}

/// What a header says.
struct Header {
    id: OctomapTreeId,
    size: u64,
    resolution: f64,
}

/// `AbstractOcTree::readHeader`: `#` comment lines, `id`, `size`, `res`, up to `data`.
fn read_header(r: &mut Bytes) -> Result<Header> {
    let mut id: Option<(String, usize)> = None;
    let mut size: Option<u64> = None;
    let mut res: Option<(f64, usize)> = None;
    loop {
        let Some((tok, at)) = r.token() else {
            return Err(r.err(r.pos, "the header ends before its `data` line"));
        };
        match tok {
            b"data" => {
                r.skip_line();
                break;
            }
            t if t.starts_with(b"#") => r.skip_line(),
            b"id" | b"size" | b"res" => {
                let Some((v, vat)) = r.token() else {
                    return Err(r.err(r.pos, "the header ends inside a line"));
                };
                let text = String::from_utf8_lossy(v).into_owned();
                match tok {
                    b"id" => id = Some((text, vat)),
                    b"size" => {
                        size = Some(text.parse().map_err(|_| {
                            r.err(vat, format!("size {text:?} is not a node count"))
                        })?)
                    }
                    _ => {
                        let v: f64 = text
                            .parse()
                            .map_err(|_| r.err(vat, format!("res {text:?} is not a number")))?;
                        res = Some((v, vat));
                    }
                }
            }
            // OctoMap warns and skips an unknown keyword's line.
            _ => {
                let _ = at;
                r.skip_line();
            }
        }
    }
    let Some((id, id_at)) = id else {
        return Err(r.err(r.pos, "the header has no `id`"));
    };
    let id = match id.as_str() {
        "OcTree" | "1" => OctomapTreeId::OcTree,
        "ColorOcTree" => OctomapTreeId::ColorOcTree,
        other => {
            return Err(r.err(
                id_at,
                format!("tree type {other:?} is not supported (OcTree and ColorOcTree are)"),
            ));
        }
    };
    let Some((resolution, res_at)) = res else {
        return Err(r.err(r.pos, "the header has no `res`"));
    };
    if !(resolution.is_finite() && resolution > 0.0) {
        return Err(r.err(res_at, format!("res {resolution} must be a positive finite number")));
    }
    Ok(Header { id, size: size.unwrap_or(0), resolution })
}

/// Read a `.bt` or `.ot` file's bytes (told apart by the first line, as OctoMap does); a
/// `.bt` without a header (OctoMap before 1.4) too.
pub fn read_octomap(bytes: &[u8], name: &str) -> Result<(OctomapTree, OctomapFormat)> {
    let mut r = Bytes { b: bytes, pos: 0, name };
    let line_end = bytes.iter().position(|&c| c == b'\n').unwrap_or(bytes.len());
    let first = &bytes[..line_end];
    if first.starts_with(BT_HEADER.as_bytes()) {
        r.pos = (line_end + 1).min(bytes.len());
        let h = read_header(&mut r)?;
        Ok((read_bt_body(&mut r, h)?, OctomapFormat::Binary))
    } else if first.starts_with(OT_HEADER.as_bytes()) {
        r.pos = (line_end + 1).min(bytes.len());
        let h = read_header(&mut r)?;
        Ok((read_ot_body(&mut r, h)?, OctomapFormat::Full))
    } else if bytes.len() >= 16 && bytes[..4] == 3i32.to_le_bytes() {
        // The legacy binary header: int 3, double res, unsigned size.
        r.pos = 4;
        let resolution = f64::from_le_bytes(r.take(8, "res")?.try_into().unwrap_or_default());
        if !(resolution.is_finite() && resolution > 0.0) {
            return Err(r.err(4, format!("res {resolution} must be a positive finite number")));
        }
        let size = u32::from_le_bytes(r.take(4, "size")?.try_into().unwrap_or_default()) as u64;
        let h = Header { id: OctomapTreeId::OcTree, size, resolution };
        Ok((read_bt_body(&mut r, h)?, OctomapFormat::Binary))
    } else {
        Err(r.err(0, format!("not an OctoMap file: the first line starts with neither {BT_HEADER:?} nor {OT_HEADER:?}")))
    }
}

/// A `Vec` for `size` nodes of `node_bytes` each, capped by what the rest of the file holds.
fn capacity(r: &Bytes, size: u64, node_bytes: usize) -> usize {
    (size.min(((r.b.len() - r.pos) / node_bytes) as u64 + 1)) as usize
}

fn check_end(r: &Bytes, h: &Header, nodes: usize) -> Result<()> {
    if nodes as u64 != h.size {
        return Err(r.err(
            r.pos,
            format!("the header's size {} does not match the {nodes} nodes in the body", h.size),
        ));
    }
    if r.pos != r.b.len() {
        return Err(r.err(r.pos, format!("{} bytes after the end of the tree", r.b.len() - r.pos)));
    }
    Ok(())
}

/// `OcTreeBaseImpl::readData`: pre-order, each node its value (and colour), then child bits.
fn read_ot_body(r: &mut Bytes, h: Header) -> Result<OctomapTree> {
    let color = h.id == OctomapTreeId::ColorOcTree;
    let node_bytes = if color { 8 } else { 5 };
    let mut t = OctomapTree::new(h.id, h.resolution);
    if h.size == 0 {
        check_end(r, &h, 0)?;
        return Ok(t);
    }
    t.nodes.reserve(capacity(r, h.size, node_bytes));
    if color {
        t.colors.reserve(capacity(r, h.size, node_bytes));
    }
    // Children still to read per open node.
    let mut open: Vec<u8> = Vec::with_capacity(17);
    loop {
        if t.nodes.len() as u64 >= h.size {
            return Err(
                r.err(r.pos, format!("more nodes in the body than the header's size {}", h.size))
            );
        }
        let at = r.pos;
        let rec = r.take(node_bytes, "a node")?;
        let log_odds = f32::from_le_bytes([rec[0], rec[1], rec[2], rec[3]]);
        if !log_odds.is_finite() {
            return Err(r.err(at, format!("log-odds {log_odds} is not finite")));
        }
        if color {
            t.colors.push([rec[4], rec[5], rec[6]]);
        }
        let children = rec[node_bytes - 1];
        if children != 0 && open.len() as u32 >= OCTOMAP_DEPTH {
            return Err(r.err(at + node_bytes - 1, "a node at the finest depth (16) has children"));
        }
        t.nodes.push(OctomapNode { log_odds, children });
        if children != 0 {
            open.push(children.count_ones() as u8);
        } else {
            // Close finished nodes.
            loop {
                match open.last_mut() {
                    None => {
                        check_end(r, &h, t.nodes.len())?;
                        return Ok(t);
                    }
                    Some(n) => {
                        *n -= 1;
                        if *n == 0 {
                            open.pop();
                        } else {
                            break;
                        }
                    }
                }
            }
        }
    }
}

/// `OccupancyOcTreeBase::readBinaryData`: two bytes of 2-bit codes per inner node, leaves at
/// OctoMap's default clamping bounds, inner nodes the max of their children — the root
/// keeps the upper bound, as `readBinaryNode` leaves it.
fn read_bt_body(r: &mut Bytes, h: Header) -> Result<OctomapTree> {
    let (min, max) = default_clamping();
    let mut t = OctomapTree::new(h.id, h.resolution);
    if h.size == 0 {
        check_end(r, &h, 0)?;
        return Ok(t);
    }
    t.nodes.reserve(capacity(r, h.size, 2).saturating_mul(4).min(h.size as usize));
    t.nodes.push(OctomapNode { log_odds: max, children: 0 });
    // An inner node being read: its index, the codes of its children still to place, its
    // depth and the maximum of its children so far (getMaxChildLogOdds).
    struct Open {
        node: usize,
        codes: u16,
        depth: u32,
        max: f32,
    }
    let read_codes =
        |r: &mut Bytes, node: usize, depth: u32, t: &mut OctomapTree| -> Result<Open> {
            let at = r.pos;
            let b = r.take(2, "a node's child codes")?;
            let codes = b[0] as u16 | (b[1] as u16) << 8;
            let mut children = 0u8;
            for c in 0..8 {
                if codes >> (2 * c) & 3 != 0 {
                    children |= 1 << c;
                }
            }
            if children != 0 && depth >= OCTOMAP_DEPTH {
                return Err(r.err(at, "a node at the finest depth (16) has children"));
            }
            t.nodes[node].children = children;
            Ok(Open { node, codes, depth, max: -f32::MAX })
        };
    let mut open: Vec<Open> = Vec::with_capacity(17);
    open.push(read_codes(r, 0, 0, &mut t)?);
    while let Some(top) = open.last_mut() {
        if top.codes == 0 {
            let (node, v) = (top.node, top.max);
            open.pop();
            if let Some(parent) = open.last_mut() {
                t.nodes[node].log_odds = v;
                parent.max = parent.max.max(v);
            }
            continue;
        }
        let c = top.codes.trailing_zeros() / 2;
        let code = top.codes >> (2 * c) & 3;
        top.codes &= !(3 << (2 * c));
        let depth = top.depth + 1;
        if t.nodes.len() as u64 >= h.size {
            return Err(
                r.err(r.pos, format!("more nodes in the body than the header's size {}", h.size))
            );
        }
        let idx = t.nodes.len();
        // Bit 2c alone: a free leaf; bit 2c+1 alone: an occupied leaf; both: inner.
        match code {
            0b01 | 0b10 => {
                let v = if code == 0b01 { min } else { max };
                t.nodes.push(OctomapNode { log_odds: v, children: 0 });
                top.max = top.max.max(v);
            }
            _ => {
                t.nodes.push(OctomapNode { log_odds: max, children: 0 });
                let o = read_codes(r, idx, depth, &mut t)?;
                open.push(o);
            }
        }
    }
    check_end(r, &h, t.nodes.len())?;
    Ok(t)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn leaf(v: f32) -> OctomapNode {
        OctomapNode { log_odds: v, children: 0 }
    }

    /// Root with child 0 inner (children 1 and 7: a free and an occupied leaf) and child 5
    /// an occupied leaf.
    fn small_tree() -> OctomapTree {
        let mut t = OctomapTree::new(OctomapTreeId::OcTree, 0.1);
        t.nodes = vec![
            OctomapNode { log_odds: 0.85, children: 0b0010_0001 },
            OctomapNode { log_odds: 0.85, children: 0b1000_0010 },
            leaf(-0.4),
            leaf(0.85),
            leaf(0.5),
        ];
        t
    }

    #[test]
    fn cpp_double_prints_as_iostream() {
        for (x, s) in [
            (0.1, "0.1"),
            (0.08, "0.08"),
            (0.05, "0.05"),
            (1.0, "1"),
            (0.3333333333, "0.333333"),
            (1e-5, "1e-05"),
            (123456.0, "123456"),
            (1234567.0, "1.23457e+06"),
            (0.0001, "0.0001"),
            (2.5e-7, "2.5e-07"),
        ] {
            assert_eq!(cpp_double(x), s, "{x}");
        }
    }

    #[test]
    fn ot_round_trips_and_has_octomap_layout() {
        let t = small_tree();
        let mut b = Vec::new();
        t.write_ot(&mut b);
        let head = "# Octomap OcTree file\n# (feel free to add / change comments, but leave the \
                    first line as it is!)\n#\nid OcTree\nsize 5\nres 0.1\ndata\n";
        assert!(b.starts_with(head.as_bytes()));
        assert_eq!(b.len(), head.len() + 5 * 5);
        assert_eq!(b[head.len() + 4], 0b0010_0001);
        let (back, f) = read_octomap(&b, "t.ot").unwrap();
        assert_eq!(f, OctomapFormat::Full);
        assert_eq!(back, t);
    }

    #[test]
    fn bt_codes_and_reading_values() {
        let t = small_tree();
        let mut b = Vec::new();
        t.write_bt(0.0, &mut b);
        let body = &b[b.len() - 4..];
        // Root: child 0 inner (bits 0 and 1), child 5 occupied (bit 2·5+1 = 11: bit 3 of the
        // second byte); node 1: child 1 free (bit 2), child 7 occupied (bit 15).
        assert_eq!(body, &[0b0000_0011, 0b0000_1000, 0b0000_0100, 0b1000_0000]);
        let (back, f) = read_octomap(&b, "t.bt").unwrap();
        assert_eq!(f, OctomapFormat::Binary);
        let (min, max) = default_clamping();
        let want: Vec<f32> = vec![max, max, min, max, max];
        assert_eq!(back.nodes.iter().map(|n| n.log_odds).collect::<Vec<_>>(), want);
        assert_eq!(
            back.nodes.iter().map(|n| n.children).collect::<Vec<_>>(),
            t.nodes.iter().map(|n| n.children).collect::<Vec<_>>()
        );
        let mut again = Vec::new();
        back.write_bt(0.0, &mut again);
        assert_eq!(again, b);
    }

    #[test]
    fn prune_stops_at_the_first_depth_without_a_collapse() {
        // A chain root → … → a node at depth 14 with 8 leaf children at depth 15 of one
        // value: OctoMap's prune starts at depth 15 (nothing), stops, and keeps them.
        let mut t = OctomapTree::new(OctomapTreeId::OcTree, 0.1);
        for _ in 0..14 {
            t.nodes.push(OctomapNode { log_odds: 1.0, children: 1 });
        }
        t.nodes.push(OctomapNode { log_odds: 1.0, children: 0xff });
        t.nodes.extend([leaf(1.0); 8]);
        let before = t.clone();
        t.prune();
        assert_eq!(t, before);
        // One depth lower, the collapse happens (depth 15 holds the node).
        let mut u = OctomapTree::new(OctomapTreeId::OcTree, 0.1);
        for _ in 0..15 {
            u.nodes.push(OctomapNode { log_odds: 1.0, children: 1 });
        }
        u.nodes.push(OctomapNode { log_odds: 1.0, children: 0xff });
        u.nodes.extend([leaf(1.0); 8]);
        u.prune();
        assert_eq!(u.nodes.len(), 16);
        assert_eq!(u.nodes[15], leaf(1.0));
    }

    fn ot_bytes(size: &str, res: &str, id: &str, body: &[u8]) -> Vec<u8> {
        let mut b = format!("{OT_HEADER}\n#\nid {id}\nsize {size}\nres {res}\ndata\n").into_bytes();
        b.extend_from_slice(body);
        b
    }

    fn err(b: &[u8]) -> String {
        read_octomap(b, "bad").unwrap_err().to_string()
    }

    #[test]
    fn bad_input_is_one_line_with_the_offset() {
        let mut body = Vec::new();
        small_tree().write_ot(&mut body);
        let good = body.clone();
        // Every truncation fails, with a byte offset, without a panic.
        for n in 0..good.len() {
            let e = err(&good[..n]);
            assert!(e.starts_with("bad: byte ") && !e.contains('\n'), "{n}: {e}");
        }
        let node = |v: f32, c: u8| {
            let mut x = v.to_le_bytes().to_vec();
            x.push(c);
            x
        };
        assert!(
            err(&ot_bytes("1", "0.1", "CountingOcTree", &node(0.0, 0)))
                .contains("\"CountingOcTree\"")
        );
        for res in ["0", "-0.1", "nan", "inf", "x"] {
            assert!(err(&ot_bytes("1", res, "OcTree", &node(0.0, 0))).contains("res"), "{res}");
        }
        // Size lies both ways; child bits pointing past the end.
        assert!(err(&ot_bytes("2", "0.1", "OcTree", &node(0.0, 0))).contains("size 2"));
        let two = [node(0.0, 1), node(0.0, 0)].concat();
        assert!(err(&ot_bytes("1", "0.1", "OcTree", &two)).contains("more nodes"));
        assert!(err(&ot_bytes("2", "0.1", "OcTree", &node(0.0, 0b11))).contains("truncated"));
        // A lying size does not allocate what it says.
        assert!(err(&ot_bytes("4000000000", "0.1", "OcTree", &node(0.0, 0))).contains("size"));
        // Not finite log-odds; trailing bytes; no header.
        assert!(err(&ot_bytes("1", "0.1", "OcTree", &node(f32::NAN, 0))).contains("finite"));
        assert!(
            err(&ot_bytes("1", "0.1", "OcTree", &[node(0.0, 0), vec![9]].concat()))
                .contains("after")
        );
        assert!(err(b"hello\n").contains("not an OctoMap file"));
        assert!(err(b"").contains("not an OctoMap file"));
    }

    #[test]
    fn a_chain_deeper_than_16_is_an_error() {
        let mut body = Vec::new();
        for _ in 0..17 {
            body.extend_from_slice(&0f32.to_le_bytes());
            body.push(1);
        }
        body.extend_from_slice(&0f32.to_le_bytes());
        body.push(0);
        assert!(err(&ot_bytes("18", "0.1", "OcTree", &body)).contains("finest depth"));
        let mut bt = format!("{BT_HEADER}\nid OcTree\nsize 18\nres 0.1\ndata\n").into_bytes();
        for _ in 0..17 {
            bt.extend_from_slice(&[0b11, 0]);
        }
        assert!(err(&bt).contains("finest depth"));
    }

    #[test]
    fn color_trees_keep_their_colour() {
        let mut t = small_tree();
        t.id = OctomapTreeId::ColorOcTree;
        t.colors = vec![[1, 2, 3], [4, 5, 6], [7, 8, 9], [10, 11, 12], [13, 14, 15]];
        let mut b = Vec::new();
        t.write_ot(&mut b);
        let (back, _) = read_octomap(&b, "c.ot").unwrap();
        assert_eq!(back, t);
    }

    proptest::proptest! {
        #[test]
        fn arbitrary_bytes_never_panic(body in proptest::collection::vec(proptest::num::u8::ANY, 0..200), size in 0u32..100) {
            let _ = read_octomap(&ot_bytes(&size.to_string(), "0.1", "OcTree", &body), "f");
            let mut bt = format!("{BT_HEADER}\nid OcTree\nsize {size}\nres 0.1\ndata\n").into_bytes();
            bt.extend_from_slice(&body);
            let _ = read_octomap(&bt, "f");
        }
    }
}

#[cfg(test)]
mod real_data {
    use super::*;

    #[test]
    fn geb079_counts_and_writes_back_byte_for_byte() {
        let Some(p) = rmap_testdata::data("octomap/geb079.bt") else { return };
        let bytes = std::fs::read(&p).unwrap();
        let (tree, format) = read_octomap(&bytes, "geb079.bt").unwrap();
        assert_eq!(format, OctomapFormat::Binary);
        assert_eq!(tree.resolution, 0.08);
        let c = tree.counts(0.0);
        // Counted apart from the reader: every 2-bit code after the `data` line.
        let body = &bytes[bytes.windows(5).position(|w| w == b"data\n").unwrap() + 5..];
        let codes = |want: u8| {
            body.iter().map(|b| (0..4).filter(|i| b >> (2 * i) & 3 == want).count()).sum::<usize>()
        };
        assert_eq!(body.len(), 2 * codes(0b11) + 2);
        assert_eq!((c.occupied_leaves, c.free_leaves), (codes(0b10), codes(0b01)));
        assert_eq!(c.nodes, 1 + codes(0b11) + codes(0b10) + codes(0b01));
        assert_eq!((c.nodes, c.occupied_leaves, c.free_leaves), (532_566, 143_729, 284_415));
        // writeBinary: maximum likelihood and prune (no change here), then the same bytes.
        let (min, max) = default_clamping();
        let mut t = tree.clone();
        t.to_max_likelihood(min, max, 0.0);
        t.prune();
        assert_eq!(t, tree);
        let mut out = Vec::new();
        t.write_bt(0.0, &mut out);
        assert!(out == bytes, "geb079.bt written back differs");
    }
}
