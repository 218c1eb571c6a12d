//! Well-formedness of an SVG document, shared by the report tests (no XML parser among the
//! dependencies).

/// Tag balance of an SVG: every start tag closed in order, one root `svg` element, no text outside it.
pub fn assert_well_formed(svg: &str, name: &str) {
    let body = svg.trim();
    assert!(
        body.starts_with("<svg") || body.starts_with("<?xml"),
        "{name}: no svg root"
    );
    assert!(body.ends_with("</svg>"), "{name}: not closed");
    let mut stack: Vec<String> = Vec::new();
    let mut rest = body;
    let mut roots = 0;
    while let Some(start) = rest.find('<') {
        let end = rest[start..].find('>').expect("unterminated tag") + start;
        let tag = &rest[start + 1..end];
        rest = &rest[end + 1..];
        if tag.starts_with('?') || tag.starts_with('!') {
            continue;
        }
        if let Some(closing) = tag.strip_prefix('/') {
            let open = stack
                .pop()
                .unwrap_or_else(|| panic!("{name}: stray </{closing}>"));
            assert_eq!(open, closing.trim(), "{name}: mismatched tags");
        } else if !tag.ends_with('/') {
            let el = tag.split_whitespace().next().unwrap().to_string();
            if stack.is_empty() {
                roots += 1;
            }
            stack.push(el);
        } else if stack.is_empty() {
            roots += 1;
        }
    }
    assert!(stack.is_empty(), "{name}: unclosed {stack:?}");
    assert_eq!(roots, 1, "{name}: one root element");
}

/// The points (pixels) of every `<polyline>` of an SVG, in document order.
pub fn polylines(svg: &str) -> Vec<Vec<(i32, i32)>> {
    svg.split("<polyline")
        .skip(1)
        .map(|element| {
            let start = element.find("points=\"").expect("a polyline has points") + 8;
            let end = element[start..].find('"').expect("closed attribute") + start;
            element[start..end]
                .split_whitespace()
                .map(|pair| {
                    let (x, y) = pair.split_once(',').expect("x,y");
                    (x.parse().expect("pixel x"), y.parse().expect("pixel y"))
                })
                .collect()
        })
        .collect()
}

/// `text` as the SVG writes it (plotters escapes `< > & " '`).
pub fn escaped(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
        .replace('\'', "&apos;")
}
