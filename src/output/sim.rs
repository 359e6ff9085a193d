//! The `.sim` encoder: one XML file per recorded frame (contract:
//! `shared/spec/scene-format.md`, section `.sim`).
//!
//! Entry points: [`write_sim`], its inverse [`read_sim`] (which refuses a truncated file
//! as truncated), and [`read_sim_header`] (a frame's `Number` and `Time` alone). The layout written is
//!
//! ```xml
//! <?xml version="1.0" encoding="UTF-8"?>
//! <Frame Number="12" Time="0.5">
//!   <Object Name="ball" UniformScale="1" Position="0 3.2 0" Rotation="0 0 0 1" Filename="ball.obj"/>
//!   <Fluid Name="honey" ParticleNumber="3">
//!     <Particles>0 0.5 0  1 0.5 0  0 1.5 0</Particles>
//!   </Fluid>
//! </Frame>
//! ```
//!
//! A pouring run (issue 26: emitters, sinks, lifespans) adds, after each fluid's
//! `<Particles>`, an `<Ids>` element with each particle's id (`particleId`) in the same
//! order, ascending: the particles then no longer keep one order from frame to frame.
//!
//! Units: `Time` in seconds, `Position` and particle coordinates in the scene's length
//! unit, `Rotation` a unit quaternion `x y z w` (dimensionless).
//!
//! Numbers are written with Rust's `Display`, which gives the shortest decimal string
//! that parses back to the same `f32`/`f64` (so every coordinate round-trips exactly),
//! never in exponent notation. Non-finite numbers (NaN, ±infinity) are refused with an
//! [`std::io::ErrorKind::InvalidData`] error: the contract forbids them and no reader of
//! the format would accept the file. Names and filenames are XML-escaped; characters
//! that XML 1.0 cannot carry at all (control characters other than tab, newline and
//! carriage return) are refused the same way.

use std::fmt::{self, Display};
use std::io::{self, BufWriter, Write};

use quick_xml::XmlVersion;
use quick_xml::events::{BytesStart, Event};
use quick_xml::reader::Reader;

use super::frame::{FluidFrame, FrameRecord, ObjectFrame};

/// Internal buffer size of the encoder (bytes).
const BUFFER_BYTES: usize = 1 << 16;

/// Writes `frame` as a `.sim` XML document to `out`.
///
/// The encoder buffers internally (64 KiB), so `out` may be an unbuffered `File`.
/// Everything is flushed before returning `Ok`.
///
/// Errors: any I/O error of `out`; `InvalidData` for a non-finite number (naming the
/// fluid or object and the particle) or a name that XML cannot carry.
pub fn write_sim(frame: &FrameRecord, out: &mut impl Write) -> io::Result<()> {
    let mut w = BufWriter::with_capacity(BUFFER_BYTES, out);
    w.write_all(b"<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n")?;
    check_finite(frame.time, || "Frame Time".to_string())?;
    writeln!(
        w,
        "<Frame Number=\"{}\" Time=\"{}\">",
        frame.number, frame.time
    )?;
    for object in &frame.objects {
        write_object(&mut w, object)?;
    }
    for fluid in &frame.fluids {
        write_fluid(&mut w, fluid)?;
    }
    w.write_all(b"</Frame>\n")?;
    w.flush()
}

fn write_object(w: &mut impl Write, o: &ObjectFrame) -> io::Result<()> {
    let what = |field: &str| format!("object \"{}\" {field}", o.name);
    check_finite(o.uniform_scale, || what("UniformScale"))?;
    for v in o.position {
        check_finite(v, || what("Position"))?;
    }
    for v in o.rotation {
        check_finite(v, || what("Rotation"))?;
    }
    w.write_all(b"  <Object Name=\"")?;
    write_escaped(w, &o.name)?;
    write!(w, "\" UniformScale=\"{}\" Position=\"", o.uniform_scale)?;
    write_list(w, &o.position)?;
    w.write_all(b"\" Rotation=\"")?;
    write_list(w, &o.rotation)?;
    w.write_all(b"\" Filename=\"")?;
    write_escaped(w, &o.filename)?;
    w.write_all(b"\"/>\n")
}

fn write_fluid(w: &mut impl Write, f: &FluidFrame) -> io::Result<()> {
    w.write_all(b"  <Fluid Name=\"")?;
    write_escaped(w, &f.name)?;
    write!(
        w,
        "\" ParticleNumber=\"{}\">\n    <Particles>",
        f.positions.len()
    )?;
    // Format into one reused text buffer and hand it over in large pieces: cheaper
    // than `write!` through the `io::Write` adapter for every number.
    let mut text = String::with_capacity(BUFFER_BYTES + 64);
    for (k, p) in f.positions.iter().enumerate() {
        for &v in p {
            if !v.is_finite() {
                return Err(invalid(format!(
                    "non-finite position {v} of particle {k} of fluid \"{}\"",
                    f.name
                )));
            }
        }
        if k > 0 {
            text.push_str("  ");
        }
        // Writing to a String cannot fail.
        let _ = fmt::Write::write_fmt(&mut text, format_args!("{} {} {}", p[0], p[1], p[2]));
        if text.len() >= BUFFER_BYTES {
            w.write_all(text.as_bytes())?;
            text.clear();
        }
    }
    w.write_all(text.as_bytes())?;
    w.write_all(b"</Particles>\n")?;
    // A pouring run (issue 26): the particles' ids, as the spec's order by scene
    // index no longer tells them.
    if !f.ids.is_empty() {
        w.write_all(b"    <Ids>")?;
        write_list(w, &f.ids)?;
        w.write_all(b"</Ids>\n")?;
    }
    w.write_all(b"  </Fluid>\n")
}

/// Writes `values` separated by single spaces.
fn write_list<T: Display>(w: &mut impl Write, values: &[T]) -> io::Result<()> {
    for (i, v) in values.iter().enumerate() {
        if i > 0 {
            w.write_all(b" ")?;
        }
        write!(w, "{v}")?;
    }
    Ok(())
}

fn check_finite(v: f64, what: impl FnOnce() -> String) -> io::Result<()> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(invalid(format!("non-finite {} ({v})", what())))
    }
}

fn invalid(message: String) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidData, message)
}

/// Writes `s` escaped for a double-quoted XML attribute value: `& < > "` as entities,
/// tab/newline/carriage return as character references (so attribute-value
/// normalisation keeps them), other C0 controls refused.
fn write_escaped(w: &mut impl Write, s: &str) -> io::Result<()> {
    let bytes = s.as_bytes();
    let mut start = 0;
    for (i, &b) in bytes.iter().enumerate() {
        let replacement: &[u8] = match b {
            b'&' => b"&amp;",
            b'<' => b"&lt;",
            b'>' => b"&gt;",
            b'"' => b"&quot;",
            b'\t' => b"&#9;",
            b'\n' => b"&#10;",
            b'\r' => b"&#13;",
            0..=0x1f => {
                return Err(invalid(format!(
                    "name {s:?} contains a control character XML cannot carry"
                )));
            }
            _ => continue,
        };
        w.write_all(&bytes[start..i])?;
        w.write_all(replacement)?;
        start = i + 1;
    }
    w.write_all(&bytes[start..])
}

/// Reads a `.sim` document written by [`write_sim`] (or by hand to the contract) back
/// into a [`FrameRecord`]. Velocities are not in a `.sim` file: every fluid's
/// `velocities` is empty. `first_id` is the number of particles of the fluids before it
/// (scene order, as the writer numbers them).
///
/// Errors: `InvalidData` naming the byte offset and what is wrong (not well-formed XML, a
/// missing or unparsable attribute, a particle count that does not match
/// `ParticleNumber`, a non-finite number); a file that ends before its `</Frame>` (a
/// truncated one) says so, with the byte and line where it ends, the element it ends
/// inside and the closing tags that should have followed.
pub fn read_sim(text: &str) -> io::Result<FrameRecord> {
    if text.trim().is_empty() {
        return Err(invalid(format!(
            "the file is empty ({} bytes): expected a <Frame> element",
            text.len()
        )));
    }
    let mut reader = Reader::from_str(text);
    let mut frame: Option<FrameRecord> = None;
    let mut fluid: Option<(FluidFrame, usize)> = None;
    let mut in_particles = false;
    let mut in_ids = false;
    let mut text_buf = String::new();
    let mut next_id: u32 = 0;
    // The elements open at this point, outermost first (`<Fluid>` with its name), for
    // a truncated file's message.
    let mut open: Vec<String> = Vec::new();
    loop {
        let at = reader.buffer_position();
        let event = match reader.read_event() {
            Ok(e) => e,
            // Every syntax error of quick-xml is a construct the input ended inside.
            Err(quick_xml::Error::Syntax(e)) => return Err(truncated(text, &open, &e.to_string())),
            Err(e) => return Err(invalid(format!("byte {at}: {e}"))),
        };
        match &event {
            Event::Start(e) => open.push(match e.name().as_ref() {
                "Fluid" => match attr(e, "Name", at) {
                    Ok(name) => format!("<Fluid Name={name:?}>"),
                    Err(_) => "<Fluid>".to_string(),
                },
                other => format!("<{other}>"),
            }),
            Event::End(_) => {
                open.pop();
            }
            Event::Eof if !open.is_empty() => return Err(truncated(text, &open, "")),
            _ => {}
        }
        match event {
            Event::Start(e) | Event::Empty(e) if e.name().as_ref() == "Frame" => {
                let (number, time) = frame_attrs(&e, at)?;
                frame = Some(FrameRecord {
                    number,
                    time,
                    fluids: Vec::new(),
                    objects: Vec::new(),
                });
            }
            Event::Start(e) | Event::Empty(e) if e.name().as_ref() == "Object" => {
                let f = frame
                    .as_mut()
                    .ok_or_else(|| invalid(format!("byte {at}: <Object> outside <Frame>")))?;
                let position = vector::<3>(&attr(&e, "Position", at)?, at, "Position")?;
                let rotation = vector::<4>(&attr(&e, "Rotation", at)?, at, "Rotation")?;
                f.objects.push(ObjectFrame {
                    name: attr(&e, "Name", at)?,
                    uniform_scale: number_attr(&e, "UniformScale", at)?,
                    position,
                    rotation,
                    filename: attr(&e, "Filename", at)?,
                });
            }
            Event::Start(e) if e.name().as_ref() == "Fluid" => {
                let count = attr(&e, "ParticleNumber", at)?
                    .parse::<usize>()
                    .map_err(|e| invalid(format!("byte {at}: Fluid ParticleNumber: {e}")))?;
                fluid = Some((
                    FluidFrame {
                        name: attr(&e, "Name", at)?,
                        positions: Vec::with_capacity(count.min(1 << 24)),
                        velocities: Vec::new(),
                        first_id: next_id,
                        ids: Vec::new(),
                    },
                    count,
                ));
            }
            Event::Start(e) if e.name().as_ref() == "Particles" => {
                in_particles = true;
                text_buf.clear();
            }
            Event::Start(e) if e.name().as_ref() == "Ids" => {
                in_ids = true;
                text_buf.clear();
            }
            Event::Text(t) if in_ids => text_buf.push_str(&t.xml10_content()),
            Event::End(e) if e.name().as_ref() == "Ids" => {
                in_ids = false;
                let (f, _) = fluid
                    .as_mut()
                    .ok_or_else(|| invalid(format!("byte {at}: <Ids> outside <Fluid>")))?;
                for x in text_buf.split_ascii_whitespace() {
                    f.ids.push(
                        x.parse::<u32>()
                            .map_err(|e| invalid(format!("byte {at}: <Ids> `{x}`: {e}")))?,
                    );
                }
            }
            Event::Text(t) if in_particles => text_buf.push_str(&t.xml10_content()),
            Event::End(e) if e.name().as_ref() == "Particles" => {
                in_particles = false;
                let (f, _) = fluid
                    .as_mut()
                    .ok_or_else(|| invalid(format!("byte {at}: <Particles> outside <Fluid>")))?;
                let mut it = text_buf.split_ascii_whitespace();
                while let Some(x) = it.next() {
                    let mut p = [0f32; 3];
                    p[0] = coordinate(x, at)?;
                    for c in &mut p[1..] {
                        let v = it.next().ok_or_else(|| {
                            invalid(format!(
                                "byte {at}: particle coordinates not a multiple of 3"
                            ))
                        })?;
                        *c = coordinate(v, at)?;
                    }
                    f.positions.push(p);
                }
            }
            Event::End(e) if e.name().as_ref() == "Fluid" => {
                let (f, count) = fluid
                    .take()
                    .ok_or_else(|| invalid(format!("byte {at}: </Fluid> without <Fluid>")))?;
                if !f.ids.is_empty() && f.ids.len() != count {
                    return Err(invalid(format!(
                        "byte {at}: fluid \"{}\" has ParticleNumber=\"{count}\" but {} ids",
                        f.name,
                        f.ids.len()
                    )));
                }
                if f.positions.len() != count {
                    return Err(invalid(format!(
                        "byte {at}: fluid \"{}\" has ParticleNumber=\"{count}\" but {} particles",
                        f.name,
                        f.positions.len()
                    )));
                }
                next_id = u32::try_from(count)
                    .ok()
                    .and_then(|c| next_id.checked_add(c))
                    .ok_or_else(|| invalid(format!("byte {at}: more than 2^32 particles")))?;
                frame
                    .as_mut()
                    .ok_or_else(|| invalid(format!("byte {at}: <Fluid> outside <Frame>")))?
                    .fluids
                    .push(f);
            }
            Event::Eof => break,
            _ => {}
        }
    }
    frame.ok_or_else(|| invalid("no <Frame> element".to_string()))
}

/// The error for a document that ends inside the elements `open` (outermost first):
/// where it ends (byte and line) and the closing tags that should have followed.
fn truncated(text: &str, open: &[String], detail: &str) -> io::Error {
    let line = 1 + text.bytes().filter(|&b| b == b'\n').count();
    let inside = if open.is_empty() {
        String::new()
    } else {
        let chain: Vec<&str> = open.iter().rev().map(String::as_str).collect();
        format!(" inside {}", chain.join(" of "))
    };
    let closers: Vec<String> = open
        .iter()
        .rev()
        .map(|o| {
            let name = o.trim_start_matches('<').trim_end_matches('>');
            format!("</{}>", name.split(' ').next().unwrap_or(name))
        })
        .collect();
    let expected = if closers.is_empty() {
        String::new()
    } else {
        format!("; expected {} to follow", closers.join(""))
    };
    let detail = if detail.is_empty() {
        String::new()
    } else {
        format!(" ({detail})")
    };
    invalid(format!(
        "truncated: the file ends at byte {} (line {line}){inside}{detail}{expected}",
        text.len()
    ))
}

/// The `Number` and `Time` of a `.sim` document's `<Frame>` element, from a prefix of the
/// file that holds it (the writer puts it in the first line after the XML declaration):
/// what a check of a whole run's frames needs without parsing every particle.
///
/// Errors: `InvalidData` as [`read_sim`] gives them for the element, or when the prefix
/// ends before it.
pub fn read_sim_header(prefix: &str) -> io::Result<(u32, f64)> {
    let mut reader = Reader::from_str(prefix);
    loop {
        let at = reader.buffer_position();
        match reader.read_event() {
            Ok(Event::Start(e) | Event::Empty(e)) if e.name().as_ref() == "Frame" => {
                return frame_attrs(&e, at);
            }
            Ok(Event::Start(e) | Event::Empty(e)) => {
                let element = e.name().as_ref().to_string();
                return Err(invalid(format!(
                    "byte {at}: <{element}> where the <Frame> element should begin"
                )));
            }
            Ok(Event::Eof) | Err(quick_xml::Error::Syntax(_)) => {
                return Err(invalid(format!(
                    "no <Frame> element in the first {} bytes",
                    prefix.len()
                )));
            }
            Err(e) => return Err(invalid(format!("byte {at}: {e}"))),
            Ok(_) => {}
        }
    }
}

/// A `<Frame>` element's `Number` and `Time` (the element at byte `at`).
fn frame_attrs(e: &BytesStart, at: u64) -> io::Result<(u32, f64)> {
    let number = attr(e, "Number", at)?
        .parse::<u32>()
        .map_err(|e| invalid(format!("byte {at}: Frame Number: {e}")))?;
    Ok((number, number_attr(e, "Time", at)?))
}

fn attr(e: &BytesStart, name: &str, at: u64) -> io::Result<String> {
    for a in e.attributes() {
        let a = a.map_err(|err| invalid(format!("byte {at}: {err}")))?;
        if a.key.as_ref() == name {
            return a
                .normalized_value(XmlVersion::Implicit1_0)
                .map(|v| v.into_owned())
                .map_err(|err| invalid(format!("byte {at}: attribute {name}: {err}")));
        }
    }
    let element = e.name().as_ref().to_string();
    Err(invalid(format!(
        "byte {at}: <{element}> has no {name} attribute"
    )))
}

fn number_attr(e: &BytesStart, name: &str, at: u64) -> io::Result<f64> {
    let v = attr(e, name, at)?;
    match v.parse::<f64>() {
        Ok(x) if x.is_finite() => Ok(x),
        _ => Err(invalid(format!(
            "byte {at}: {name}=\"{v}\" is not a finite number"
        ))),
    }
}

fn vector<const N: usize>(text: &str, at: u64, name: &str) -> io::Result<[f64; N]> {
    let parts: Vec<&str> = text.split_ascii_whitespace().collect();
    let bad = || {
        invalid(format!(
            "byte {at}: {name}=\"{text}\" is not {N} finite numbers"
        ))
    };
    if parts.len() != N {
        return Err(bad());
    }
    let mut out = [0.0; N];
    for (o, p) in out.iter_mut().zip(parts) {
        *o = p
            .parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(bad)?;
    }
    Ok(out)
}

fn coordinate(s: &str, at: u64) -> io::Result<f32> {
    s.parse::<f32>()
        .ok()
        .filter(|x| x.is_finite())
        .ok_or_else(|| {
            invalid(format!(
                "byte {at}: particle coordinate \"{s}\" is not a finite number"
            ))
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn escaped(s: &str) -> String {
        let mut v = Vec::new();
        write_escaped(&mut v, s).unwrap();
        String::from_utf8(v).unwrap()
    }

    #[test]
    fn escapes_specials() {
        assert_eq!(escaped("a&b<c>d\"e'f"), "a&amp;b&lt;c&gt;d&quot;e'f");
        assert_eq!(escaped("x\ty\n"), "x&#9;y&#10;");
        assert_eq!(escaped("héllo"), "héllo");
        let mut v = Vec::new();
        assert!(write_escaped(&mut v, "bad\u{1}").is_err());
    }

    #[test]
    fn matches_spec_example() {
        let frame = FrameRecord {
            number: 12,
            time: 0.5,
            fluids: vec![FluidFrame {
                name: "honey".into(),
                positions: vec![[0.0, 0.5, 0.0], [1.0, 0.5, 0.0], [0.0, 1.5, 0.0]],
                velocities: vec![[0.0; 3]; 3],
                first_id: 0,
                ids: Vec::new(),
            }],
            objects: vec![ObjectFrame {
                name: "ball".into(),
                uniform_scale: 1.0,
                position: [0.0, 3.2, 0.0],
                rotation: [0.0, 0.0, 0.0, 1.0],
                filename: "ball.obj".into(),
            }],
        };
        let mut v = Vec::new();
        write_sim(&frame, &mut v).unwrap();
        let expected = r#"<?xml version="1.0" encoding="UTF-8"?>
<Frame Number="12" Time="0.5">
  <Object Name="ball" UniformScale="1" Position="0 3.2 0" Rotation="0 0 0 1" Filename="ball.obj"/>
  <Fluid Name="honey" ParticleNumber="3">
    <Particles>0 0.5 0  1 0.5 0  0 1.5 0</Particles>
  </Fluid>
</Frame>
"#;
        assert_eq!(String::from_utf8(v).unwrap(), expected);
    }

    #[test]
    fn refuses_nan() {
        let frame = FrameRecord {
            number: 1,
            time: 0.0,
            fluids: vec![FluidFrame {
                name: "f".into(),
                positions: vec![[0.0, f32::NAN, 0.0]],
                velocities: vec![[0.0; 3]],
                first_id: 0,
                ids: Vec::new(),
            }],
            objects: vec![],
        };
        let err = write_sim(&frame, &mut Vec::new()).unwrap_err();
        assert_eq!(err.kind(), io::ErrorKind::InvalidData);
        assert!(
            err.to_string().contains("particle 0 of fluid \"f\""),
            "{err}"
        );
    }

    #[test]
    fn a_truncated_file_is_reported_as_truncated() {
        let text = "<?xml version=\"1.0\"?>\n<Frame Number=\"1\" Time=\"0.5\">\n  <Fluid Name=\"f\" ParticleNumber=\"2\">\n    <Particles>0 0 0  1 1 1</Particles>\n  </Fluid>\n</Frame>\n";
        assert!(read_sim(text).is_ok());
        let inside = text.find("1 1 1").unwrap();
        let e = read_sim(&text[..inside]).unwrap_err().to_string();
        assert!(
            e.contains(&format!(
                "truncated: the file ends at byte {inside} (line 4)"
            )) && e.contains("inside <Particles> of <Fluid Name=\"f\"> of <Frame>")
                && e.contains("expected </Particles></Fluid></Frame>"),
            "{e}"
        );
        let close = text.rfind("</Frame>").unwrap();
        let e = read_sim(&text[..close]).unwrap_err().to_string();
        assert!(
            e.contains("truncated") && e.contains("expected </Frame>"),
            "{e}"
        );
        let e = read_sim(&text[..text.find("ParticleNumber").unwrap()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("truncated") && e.contains("not closed"), "{e}");
        let e = read_sim("").unwrap_err().to_string();
        assert!(e.contains("empty"), "{e}");
        assert_eq!(read_sim_header(&text[..60]).unwrap(), (1, 0.5));
    }
}
