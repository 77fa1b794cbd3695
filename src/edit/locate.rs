//! Where in a script's text a planning problem points: the field path a problem starts with
//! (`operations[1] (Copy).to[0]`, `inputs.table`, `renders[0].views`, `renderer`) found by a
//! bracket-aware scan of the RON text (comments and strings skipped). The line and column are
//! 1-based, like the parser's.

/// Byte offsets of the significant characters of `text`: every character outside comments and
/// string literals, with its nesting depth (of `(`, `[`, `{`) before it.
fn tokens(text: &str) -> Vec<(usize, char, usize)> {
    let b: Vec<(usize, char)> = text.char_indices().collect();
    let mut out = vec![];
    let (mut i, mut depth) = (0, 0usize);
    while i < b.len() {
        let (at, c) = b[i];
        let next = b.get(i + 1).map(|x| x.1);
        match (c, next) {
            ('/', Some('/')) => {
                while i < b.len() && b[i].1 != '\n' {
                    i += 1;
                }
                continue;
            }
            ('/', Some('*')) => {
                i += 2;
                while i + 1 < b.len() && !(b[i].1 == '*' && b[i + 1].1 == '/') {
                    i += 1;
                }
                i += 2;
                continue;
            }
            ('"', _) => {
                out.push((at, c, depth));
                i += 1;
                while i < b.len() && b[i].1 != '"' {
                    i += if b[i].1 == '\\' { 2 } else { 1 };
                }
                i += 1;
                continue;
            }
            _ => {}
        }
        match c {
            '(' | '[' | '{' => {
                out.push((at, c, depth));
                depth += 1;
            }
            ')' | ']' | '}' => {
                depth = depth.saturating_sub(1);
                out.push((at, c, depth));
            }
            _ => out.push((at, c, depth)),
        }
        i += 1;
    }
    out
}

/// Offset of identifier `key` followed by `:` at depth `depth` within `toks[from..to]`.
fn find_key(text: &str, toks: &[(usize, char, usize)], key: &str, depth: usize) -> Option<usize> {
    let mut k = 0;
    while k < toks.len() {
        let (at, _, d) = toks[k];
        if d == depth && text[at..].starts_with(key) {
            let before_ok = at == 0 || !text[..at].chars().next_back().is_some_and(|c| c.is_alphanumeric() || c == '_');
            let rest = &text[at + key.len()..];
            let after = rest.trim_start();
            if before_ok && after.starts_with(':') {
                return Some(k);
            }
            // a quoted map key: "name":
            if before_ok && key.starts_with('"') && after.starts_with(':') {
                return Some(k);
            }
        }
        k += 1;
    }
    None
}

/// Token index of the `n`-th element inside the bracket that opens at token `open`.
fn nth_element(toks: &[(usize, char, usize)], open: usize, n: usize) -> Option<usize> {
    let depth = toks[open].2 + 1;
    let mut count = 0;
    let mut k = open + 1;
    let mut start = Some(k);
    while k < toks.len() {
        let (_, c, d) = toks[k];
        if d < depth {
            break;
        }
        if d == depth && c == ',' {
            count += 1;
            start = Some(k + 1);
        } else if count == n && start.is_some() && !c.is_whitespace() {
            return Some(k);
        }
        k += 1;
    }
    None
}

/// The token range of the value that starts at token `k` (up to the next `,` or closing bracket
/// at its depth).
fn value_end(toks: &[(usize, char, usize)], k: usize) -> usize {
    let depth = toks[k].2;
    let mut j = k;
    while j < toks.len() {
        let (_, c, d) = toks[j];
        if d < depth || (d == depth && j > k && (c == ',' || c == ')' || c == ']' || c == '}')) {
            return j;
        }
        j += 1;
    }
    toks.len()
}

fn line_col(text: &str, at: usize) -> (usize, usize) {
    let before = &text[..at.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map(|l| l.chars().count()).unwrap_or(0) + 1;
    (line, col)
}

/// The 1-based line and column of the field path that `problem` starts with, in `text`.
pub fn locate(text: &str, problem: &str) -> Option<(usize, usize)> {
    let toks = tokens(text);
    // the script's own parenthesis: depth 1 holds the top-level fields
    let path = problem.split(':').next()?.trim();
    let mut parts = path.split('.').map(str::trim);
    let head = parts.next()?;
    let (name, index) = match head.find('[') {
        Some(i) => (&head[..i], head[i + 1..].split(']').next().and_then(|s| s.parse::<usize>().ok())),
        None => (head.split_whitespace().next().unwrap_or(head), None),
    };
    let key = find_key(text, &toks, name, 1)?;
    let mut best = toks[key].0;
    // the value after `name:`
    let mut k = key + 1;
    while k < toks.len() && toks[k].1 != ':' {
        k += 1;
    }
    k += 1;
    while k < toks.len() && toks[k].1.is_whitespace() {
        k += 1;
    }
    if k >= toks.len() {
        return Some(line_col(text, best));
    }
    let mut scope = if let Some(n) = index {
        let el = nth_element(&toks, k, n)?;
        best = toks[el].0;
        el..value_end(&toks, el)
    } else {
        k..value_end(&toks, k)
    };
    for p in parts {
        // `inputs.NAME`: a quoted map key; `region`, `to[0]`, `views`: a field of the element
        let (field, idx) = match p.find('[') {
            Some(i) => (&p[..i], p[i + 1..].split(']').next().and_then(|s| s.parse::<usize>().ok())),
            None => (p, None),
        };
        let field = field.split_whitespace().next().unwrap_or(field);
        let sub = &toks[scope.clone()];
        let quoted = format!("\"{field}\"");
        let depth = sub.iter().map(|t| t.2).min().unwrap_or(0) + 1;
        let found = find_key(text, sub, field, depth).or_else(|| find_key(text, sub, &quoted, depth));
        let Some(f) = found else { break };
        let fk = scope.start + f;
        best = toks[fk].0;
        let mut v = fk + 1;
        while v < scope.end && !matches!(toks[v].1, '[' | '(' | '{') && toks[v].1 != ',' {
            v += 1;
        }
        if let Some(n) = idx {
            if v < scope.end && toks[v].1 == '[' {
                if let Some(el) = nth_element(&toks, v, n) {
                    best = toks[el].0;
                    scope = el..value_end(&toks, el);
                    continue;
                }
            }
            break;
        }
        scope = fk..value_end(&toks, v.min(toks.len() - 1));
    }
    Some(line_col(text, best))
}

#[cfg(test)]
mod tests {
    use super::*;

    const TEXT: &str = r#"// a comment with operations: in it
Edit(
    renderer: "r.safetensors",
    inputs: {
        "table": File("t.safetensors"), // "toy": not this
        "toy": File("toy.safetensors"),
    },
    operations: [
        Remove(volume: "table", region: All),
        Copy(volume: "table",
             region: Box(min: (0, 0, 0), max: (1, 1, 1)),
             to: [(translate: (1, 0, 0)), (scale: 0.0)]),
    ],
    renders: [(volumes: ["table"], out: "o", views: Orbit())],
)"#;

    #[test]
    fn problems_point_at_their_fields() {
        assert_eq!(locate(TEXT, "renderer: cannot read"), Some((3, 5)));
        assert_eq!(locate(TEXT, "inputs.toy: not found"), Some((6, 9)));
        assert_eq!(locate(TEXT, "operations[0] (Remove): unknown volume"), Some((9, 9)));
        assert_eq!(locate(TEXT, "operations[1] (Copy).region: lies outside"), Some((11, 14)));
        assert_eq!(locate(TEXT, "operations[1] (Copy).to[1]: degenerate transform"), Some((12, 43)));
        assert_eq!(locate(TEXT, "renders[0].views: Orbit needs"), Some((14, 46)));
        assert_eq!(locate(TEXT, "nothing: here"), None);
    }
}
