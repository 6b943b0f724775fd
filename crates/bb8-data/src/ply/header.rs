//! The PLY header: magic, format line, comments, elements and their properties.
//!
//! Reference: Greg Turk, "The PLY Polygon File Format" (1994), and the type
//! aliases (`int8` … `float64`) that the rply and VCG writers use.

/// The longest header we accept [bytes]. Real headers are well under 2 KiB;
/// the bound stops a file of garbage from being scanned line by line as one.
pub(crate) const MAX_HEADER_BYTES: usize = 1 << 20;

/// How the body is encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlyFormat {
    /// Whitespace-separated decimal numbers, one element per line.
    Ascii,
    /// Packed binary values, least significant byte first.
    BinaryLittleEndian,
    /// Packed binary values, most significant byte first.
    BinaryBigEndian,
}

impl PlyFormat {
    /// The keyword of the `format` header line.
    pub fn keyword(self) -> &'static str {
        match self {
            Self::Ascii => "ascii",
            Self::BinaryLittleEndian => "binary_little_endian",
            Self::BinaryBigEndian => "binary_big_endian",
        }
    }
}

/// A scalar property type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    /// Parses a type name, with the sized aliases.
    pub(crate) fn parse(name: &str) -> Option<Self> {
        Some(match name {
            "char" | "int8" => Self::I8,
            "uchar" | "uint8" => Self::U8,
            "short" | "int16" => Self::I16,
            "ushort" | "uint16" => Self::U16,
            "int" | "int32" => Self::I32,
            "uint" | "uint32" => Self::U32,
            "float" | "float32" => Self::F32,
            "double" | "float64" => Self::F64,
            _ => return None,
        })
    }

    /// The type name written by our writer.
    pub(crate) fn name(self) -> &'static str {
        match self {
            Self::I8 => "char",
            Self::U8 => "uchar",
            Self::I16 => "short",
            Self::U16 => "ushort",
            Self::I32 => "int",
            Self::U32 => "uint",
            Self::F32 => "float",
            Self::F64 => "double",
        }
    }

    /// Size in the binary encodings [bytes].
    pub(crate) fn size(self) -> usize {
        match self {
            Self::I8 | Self::U8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::F64 => 8,
        }
    }

    /// Whether the type is floating point.
    pub(crate) fn is_float(self) -> bool {
        matches!(self, Self::F32 | Self::F64)
    }

    /// The inclusive value range of an integer type (as f64, exact).
    pub(crate) fn int_range(self) -> (f64, f64) {
        match self {
            Self::I8 => (i8::MIN as f64, i8::MAX as f64),
            Self::U8 => (0.0, u8::MAX as f64),
            Self::I16 => (i16::MIN as f64, i16::MAX as f64),
            Self::U16 => (0.0, u16::MAX as f64),
            Self::I32 => (i32::MIN as f64, i32::MAX as f64),
            Self::U32 => (0.0, u32::MAX as f64),
            Self::F32 => (f32::MIN as f64, f32::MAX as f64),
            Self::F64 => (f64::MIN, f64::MAX),
        }
    }
}

/// A property: one scalar, or a list with a count type and an item type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum PropKind {
    Scalar(Scalar),
    List { count: Scalar, item: Scalar },
}

/// A named property of an element.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct Property {
    pub(crate) name: String,
    pub(crate) kind: PropKind,
}

/// An element declaration: its name, instance count and properties.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct Element {
    pub(crate) name: String,
    pub(crate) count: usize,
    pub(crate) props: Vec<Property>,
}

impl Element {
    /// The fewest body bytes one instance can take: binary sizes (a list
    /// at least its count), or two characters (a digit and a separator)
    /// per scalar or list count in ascii.
    pub(crate) fn min_instance_bytes(&self, format: PlyFormat) -> usize {
        self.props
            .iter()
            .map(|p| match (format, p.kind) {
                (PlyFormat::Ascii, _) => 2,
                (_, PropKind::Scalar(s)) => s.size(),
                (_, PropKind::List { count, .. }) => count.size(),
            })
            .sum()
    }

    /// The index of the property called one of `names`.
    pub(crate) fn find(&self, names: &[&str]) -> Option<usize> {
        self.props
            .iter()
            .position(|p| names.contains(&p.name.as_str()))
    }
}

/// A parsed header.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct Header {
    pub(crate) format: PlyFormat,
    pub(crate) elements: Vec<Element>,
    /// The name in a `comment TextureFile NAME` line, if any.
    pub(crate) texture_file: Option<String>,
    /// Offset of the first body byte in the file.
    pub(crate) body_offset: usize,
    /// Number of header lines (the body starts on the next line).
    pub(crate) header_lines: usize,
}

/// Parses the header at the start of `bytes`. Errors are one lowercase
/// sentence with the header line number.
pub(crate) fn parse_header(bytes: &[u8]) -> Result<Header, String> {
    let magic_len = if bytes.starts_with(b"ply\n") {
        4
    } else if bytes.starts_with(b"ply\r\n") {
        5
    } else {
        return Err("bad magic: a PLY file starts with the line \"ply\"".into());
    };
    let mut pos = magic_len;
    let mut line_no = 1usize;
    let mut format = None;
    let mut elements: Vec<Element> = Vec::new();
    let mut texture_file = None;
    loop {
        if pos >= bytes.len() || pos > MAX_HEADER_BYTES {
            return Err(if pos > MAX_HEADER_BYTES {
                format!("header longer than {MAX_HEADER_BYTES} bytes without end_header")
            } else {
                "truncated header: no end_header line".into()
            });
        }
        let rest = &bytes[pos..];
        let Some(nl) = rest.iter().position(|&b| b == b'\n') else {
            return Err("truncated header: no end_header line".into());
        };
        line_no += 1;
        let line = std::str::from_utf8(&rest[..nl])
            .map_err(|_| format!("header line {line_no} is not text"))?;
        pos += nl + 1;
        let line = line.trim_end_matches('\r');
        let mut words = line.split_ascii_whitespace();
        let Some(keyword) = words.next() else {
            continue;
        };
        match keyword {
            "end_header" => break,
            "format" => {
                if format.is_some() {
                    return Err(format!("header line {line_no}: a second format line"));
                }
                let f = match words.next() {
                    Some("ascii") => PlyFormat::Ascii,
                    Some("binary_little_endian") => PlyFormat::BinaryLittleEndian,
                    Some("binary_big_endian") => PlyFormat::BinaryBigEndian,
                    other => {
                        return Err(format!(
                            "header line {line_no}: unknown format {:?}",
                            other.unwrap_or("")
                        ))
                    }
                };
                match words.next() {
                    Some("1.0") | Some("1") => {}
                    other => {
                        return Err(format!(
                            "header line {line_no}: unsupported PLY version {:?}",
                            other.unwrap_or("")
                        ))
                    }
                }
                format = Some(f);
            }
            "comment" => {
                let name = line
                    .trim_start()
                    .strip_prefix("comment")
                    .map(str::trim_start)
                    .and_then(|rest| rest.strip_prefix("TextureFile"))
                    .filter(|name| name.starts_with(|c: char| c.is_ascii_whitespace()))
                    .map(str::trim);
                if let Some(name) = name.filter(|n| !n.is_empty()) {
                    texture_file = Some(name.to_string());
                }
            }
            "obj_info" => {}
            "element" => {
                let (Some(name), Some(count), None) = (words.next(), words.next(), words.next())
                else {
                    return Err(format!(
                        "header line {line_no}: expected \"element NAME COUNT\""
                    ));
                };
                let count: usize = count.parse().map_err(|_| {
                    format!("header line {line_no}: element count {count:?} is not a count")
                })?;
                if elements.iter().any(|e| e.name == name) {
                    return Err(format!(
                        "header line {line_no}: element {name:?} declared twice"
                    ));
                }
                elements.push(Element {
                    name: name.to_string(),
                    count,
                    props: Vec::new(),
                });
            }
            "property" => {
                let Some(element) = elements.last_mut() else {
                    return Err(format!(
                        "header line {line_no}: property before any element"
                    ));
                };
                let words: Vec<&str> = words.collect();
                let (kind, name) = match words.as_slice() {
                    ["list", count, item, name] => {
                        let count = parse_type(count, line_no)?;
                        if count.is_float() {
                            return Err(format!(
                                "header line {line_no}: list count type {count:?} is not an integer type",
                                count = count.name()
                            ));
                        }
                        let item = parse_type(item, line_no)?;
                        (PropKind::List { count, item }, *name)
                    }
                    [ty, name] => (PropKind::Scalar(parse_type(ty, line_no)?), *name),
                    _ => {
                        return Err(format!(
                            "header line {line_no}: expected \"property TYPE NAME\" or \"property list COUNT_TYPE ITEM_TYPE NAME\""
                        ))
                    }
                };
                if element.props.iter().any(|p| p.name == name) {
                    return Err(format!(
                        "header line {line_no}: property {name:?} declared twice in element {:?}",
                        element.name
                    ));
                }
                element.props.push(Property {
                    name: name.to_string(),
                    kind,
                });
            }
            other => return Err(format!("header line {line_no}: unknown keyword {other:?}")),
        }
    }
    let format = format.ok_or_else(|| "header has no format line".to_string())?;
    let body_len = bytes.len() - pos;
    let mut needed = 0usize;
    for e in &elements {
        if e.count > 0 && e.props.is_empty() {
            return Err(format!(
                "element {:?} has {} instances but no properties",
                e.name, e.count
            ));
        }
        // A header claiming more instances than the body can hold is rejected
        // before anything is allocated for them.
        needed = needed.saturating_add(e.count.saturating_mul(e.min_instance_bytes(format)));
        if needed > body_len.saturating_add(1) {
            return Err(format!(
                "truncated body: with element {:?} claiming {} instances the body needs at least {needed} bytes, but it has {body_len}",
                e.name, e.count
            ));
        }
    }
    Ok(Header {
        format,
        elements,
        texture_file,
        body_offset: pos,
        header_lines: line_no,
    })
}

fn parse_type(name: &str, line_no: usize) -> Result<Scalar, String> {
    Scalar::parse(name)
        .ok_or_else(|| format!("header line {line_no}: unknown property type {name:?}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_elements_properties_and_texture() {
        let bytes: &[u8] =
            b"ply\r\nformat binary_big_endian 1.0\r\ncomment TextureFile my tex.png\r\n\
              element vertex 1\r\nproperty float32 x\r\nproperty list uint8 int32 idx\r\n\
              end_header\r\n0123456789";
        let h = parse_header(bytes).unwrap();
        assert_eq!(h.format, PlyFormat::BinaryBigEndian);
        assert_eq!(h.texture_file.as_deref(), Some("my tex.png"));
        assert_eq!(h.elements.len(), 1);
        assert_eq!(h.elements[0].props[0].kind, PropKind::Scalar(Scalar::F32));
        assert_eq!(
            h.elements[0].props[1].kind,
            PropKind::List {
                count: Scalar::U8,
                item: Scalar::I32
            }
        );
        assert_eq!(&bytes[h.body_offset..], b"0123456789");
    }

    #[test]
    fn rejects_malformed_headers() {
        let cases: &[(&[u8], &str)] = &[
            (b"plx\nformat ascii 1.0\nend_header\n", "bad magic"),
            (b"ply\nformat ascii 1.0\nelement vertex 3\n", "truncated header"),
            (b"ply\nformat utf8 1.0\nend_header\n", "unknown format"),
            (b"ply\nformat ascii 2.0\nend_header\n", "version"),
            (b"ply\nend_header\n", "no format"),
            (b"ply\nformat ascii 1.0\nproperty float x\nend_header\n", "before any element"),
            (b"ply\nformat ascii 1.0\nelement v 1\nproperty half x\nend_header\n1\n", "unknown property type"),
            (b"ply\nformat ascii 1.0\nelement v 1\nproperty list float int i\nend_header\n1\n", "not an integer type"),
            (b"ply\nformat ascii 1.0\nelement v x\nend_header\n", "not a count"),
            (b"ply\nformat ascii 1.0\nfoo\nend_header\n", "unknown keyword"),
            (b"ply\nformat ascii 1.0\nelement v 1000000000000\nproperty float x\nend_header\n1 2\n", "claiming 1000000000000 instances"),
        ];
        for (bytes, needle) in cases {
            let e = parse_header(bytes).unwrap_err();
            assert!(e.contains(needle), "{e:?} lacks {needle:?}");
        }
    }
}
