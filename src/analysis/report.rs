//! Tables of results, rendered for the terminal, Markdown documents and CSV.

/// A table of strings with a header row.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Table {
    /// Column names.
    pub header: Vec<String>,
    /// Rows (each as long as the header).
    pub rows: Vec<Vec<String>>,
}

impl Table {
    /// An empty table with these columns.
    pub fn new(header: &[&str]) -> Self {
        Self {
            header: header.iter().map(|s| s.to_string()).collect(),
            rows: Vec::new(),
        }
    }

    /// Appends a row (padded or cut to the header's width).
    pub fn push(&mut self, mut row: Vec<String>) {
        row.resize(self.header.len(), String::new());
        self.rows.push(row);
    }

    fn widths(&self) -> Vec<usize> {
        let mut w: Vec<usize> = self.header.iter().map(|h| h.chars().count()).collect();
        for r in &self.rows {
            for (i, c) in r.iter().enumerate() {
                w[i] = w[i].max(c.chars().count());
            }
        }
        w
    }

    /// Aligned columns for the terminal, each line indented by `indent` spaces.
    pub fn to_text(&self, indent: usize) -> String {
        let w = self.widths();
        let line = |cells: &[String]| {
            let mut s = " ".repeat(indent);
            for (i, c) in cells.iter().enumerate() {
                if i > 0 {
                    s.push_str("  ");
                }
                let pad = w[i] - c.chars().count();
                if i == 0 || i + 1 == cells.len() {
                    s.push_str(c);
                    if i + 1 < cells.len() {
                        s.push_str(&" ".repeat(pad));
                    }
                } else {
                    s.push_str(&" ".repeat(pad));
                    s.push_str(c);
                }
            }
            s.trim_end().to_string() + "\n"
        };
        let mut out = line(&self.header);
        for r in &self.rows {
            out.push_str(&line(r));
        }
        out
    }

    /// A GitHub-flavoured Markdown table.
    pub fn to_markdown(&self) -> String {
        let esc = |c: &String| c.replace('|', "\\|");
        let mut out = format!(
            "| {} |\n|{}|\n",
            self.header.iter().map(esc).collect::<Vec<_>>().join(" | "),
            self.header
                .iter()
                .map(|_| "---")
                .collect::<Vec<_>>()
                .join("|")
        );
        for r in &self.rows {
            out.push_str(&format!(
                "| {} |\n",
                r.iter().map(esc).collect::<Vec<_>>().join(" | ")
            ));
        }
        out
    }

    /// RFC 4180 CSV (fields with commas, quotes or newlines quoted).
    pub fn to_csv(&self) -> String {
        let field = |c: &String| {
            if c.contains([',', '"', '\n']) {
                format!("\"{}\"", c.replace('"', "\"\""))
            } else {
                c.clone()
            }
        };
        let mut out = String::new();
        for r in std::iter::once(&self.header).chain(&self.rows) {
            out.push_str(&r.iter().map(field).collect::<Vec<_>>().join(","));
            out.push('\n');
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::Table;

    #[test]
    fn renders_markdown_text_and_quoted_csv() {
        let mut t = Table::new(&["model", "t_rel %", "rates"]);
        t.push(vec![
            "vio-hard".into(),
            "3.10".into(),
            "visual 0.6, inertial 0.4".into(),
        ]);
        assert_eq!(
            t.to_markdown(),
            "| model | t_rel % | rates |\n|---|---|---|\n| vio-hard | 3.10 | visual 0.6, inertial 0.4 |\n"
        );
        assert_eq!(
            t.to_csv(),
            "model,t_rel %,rates\nvio-hard,3.10,\"visual 0.6, inertial 0.4\"\n"
        );
        let text = t.to_text(2);
        assert!(text.starts_with("  model     t_rel %  rates\n"), "{text}");
        assert!(text.contains("  vio-hard     3.10  visual"), "{text}");
    }
}
