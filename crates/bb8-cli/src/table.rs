//! A small plain-text table: a header, rows and horizontal rules, columns
//! padded to their widest cell and separated by two spaces.

/// How a column's cells are padded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Align {
    /// Text: padded on the right.
    Left,
    /// Numbers: padded on the left.
    Right,
}

/// Spaces between two columns.
const COLUMN_GAP: &str = "  ";

/// One line of the table body.
#[derive(Debug, Clone)]
enum Line {
    Cells(Vec<String>),
    Rule,
}

/// A table being built; [`Table::render`] lays it out.
#[derive(Debug, Clone)]
pub struct Table {
    header: Vec<String>,
    align: Vec<Align>,
    lines: Vec<Line>,
}

impl Table {
    /// A table with these column titles and alignments.
    pub fn new(columns: &[(&str, Align)]) -> Self {
        Self {
            header: columns.iter().map(|(t, _)| (*t).to_string()).collect(),
            align: columns.iter().map(|(_, a)| *a).collect(),
            lines: Vec::new(),
        }
    }

    /// Appends a row. A short row leaves its last columns empty; extra cells
    /// make extra right-aligned columns.
    pub fn row(&mut self, cells: Vec<String>) {
        self.lines.push(Line::Cells(cells));
    }

    /// Appends a horizontal rule across the whole table.
    pub fn rule(&mut self) {
        self.lines.push(Line::Rule);
    }

    /// The table as text: the header, a rule, then the lines; every line ends
    /// with `\n` and has no trailing spaces.
    pub fn render(&self) -> String {
        let n_cols = self
            .lines
            .iter()
            .filter_map(|l| match l {
                Line::Cells(c) => Some(c.len()),
                Line::Rule => None,
            })
            .fold(self.header.len(), usize::max);
        let mut widths = vec![0usize; n_cols];
        let mut widen = |cells: &[String]| {
            for (w, c) in widths.iter_mut().zip(cells) {
                *w = (*w).max(c.chars().count());
            }
        };
        widen(&self.header);
        for l in &self.lines {
            if let Line::Cells(c) = l {
                widen(c);
            }
        }
        let total = widths.iter().sum::<usize>() + COLUMN_GAP.len() * n_cols.saturating_sub(1);
        let rule = "-".repeat(total);

        let mut out = String::new();
        self.push_cells(&mut out, &self.header, &widths);
        out.push_str(&rule);
        out.push('\n');
        for l in &self.lines {
            match l {
                Line::Cells(c) => self.push_cells(&mut out, c, &widths),
                Line::Rule => {
                    out.push_str(&rule);
                    out.push('\n');
                }
            }
        }
        out
    }

    fn push_cells(&self, out: &mut String, cells: &[String], widths: &[usize]) {
        let mut line = String::new();
        for (i, w) in widths.iter().enumerate() {
            if i > 0 {
                line.push_str(COLUMN_GAP);
            }
            let cell = cells.get(i).map_or("", String::as_str);
            let pad = " ".repeat(w.saturating_sub(cell.chars().count()));
            match self.align.get(i).copied().unwrap_or(Align::Right) {
                Align::Left => {
                    line.push_str(cell);
                    line.push_str(&pad);
                }
                Align::Right => {
                    line.push_str(&pad);
                    line.push_str(cell);
                }
            }
        }
        out.push_str(line.trim_end());
        out.push('\n');
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(v: &[&str]) -> Vec<String> {
        v.iter().map(|c| (*c).to_string()).collect()
    }

    #[test]
    fn pads_and_aligns_columns() {
        let mut t = Table::new(&[("object", Align::Left), ("AR", Align::Right)]);
        t.row(s(&["1", "0.5000"]));
        t.rule();
        t.row(s(&["pooled", "1.0000"]));
        assert_eq!(
            t.render(),
            "object      AR\n\
             --------------\n\
             1       0.5000\n\
             --------------\n\
             pooled  1.0000\n"
        );
    }

    #[test]
    fn short_rows_leave_cells_empty_and_long_rows_add_columns() {
        let mut t = Table::new(&[("a", Align::Left), ("b", Align::Right)]);
        t.row(s(&["x"]));
        t.row(s(&["y", "2", "333"]));
        assert_eq!(t.render(), "a  b\n---------\nx\ny  2  333\n");
    }

    #[test]
    fn widths_count_characters_not_bytes() {
        let mut t = Table::new(&[("5cm5°", Align::Right)]);
        t.row(s(&["1"]));
        assert_eq!(t.render(), "5cm5°\n-----\n    1\n");
    }

    #[test]
    fn empty_table_is_its_header() {
        let t = Table::new(&[("only", Align::Left)]);
        assert_eq!(t.render(), "only\n----\n");
    }
}
