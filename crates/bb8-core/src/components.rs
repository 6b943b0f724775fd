//! Post-processing of the two-level segmentation (paper §3.1, Fig. 2):
//! thresholding a score map, connected components, the largest component,
//! its cell count, centroid and box, and the coarse-cell ↔ patch ↔ pixel
//! mapping that drives the fine net. All buffers are caller-provided.
//!
//! # Grids and pixels
//! The image is resized to 512×384 and split into a 4×3 grid of 128×128
//! regions. The coarse net `f1` segments each region into 8×8 cells, so the
//! coarse mask is a 32×24 grid ([`COARSE_GRID`]) whose cell `(x, y)` covers
//! the 16×16 pixels `[16x, 16x + 16) × [16y, 16y + 16)` of the 512×384 image
//! and is cell `(x mod 8, y mod 8)` of region `(x div 8, y div 8)`
//! ([`CellIndex::region`]). The fine net `f2` runs on the 16×16 patch of every
//! active coarse cell ([`coarse_patch_px`]) and gives 2×2 fine cells of 8×8
//! pixels each ([`fine_cells_of_coarse`]), so the fine mask is a 64×48 grid
//! ([`FINE_GRID`]); at the original 640×480 a fine cell is 10×10 pixels.
//!
//! Positions inside a grid are in cells, with the centre of cell `(x, y)` at
//! `(x, y)`. They map to an image of any size by [`cells_to_px`]: pixel
//! centres are at integer coordinates ([`crate::camera`]), so a cell `s` pixels
//! wide has its centre at `(x + 0.5)·s − 0.5`.
//!
//! # Labelling
//! A flood fill over an explicit caller stack (each cell pushed once, marked
//! on push, so `w·h` entries always suffice), raster-order seeds, labels
//! 1, 2, … in order of their first cell; 0 is background. The largest
//! component is the one with most cells, the earliest label on a tie.

use nalgebra::Point2;

use crate::{Box2, GeomError};

/// Width of the segmentation input image \[px\] (paper §3.1).
pub const SEG_INPUT_W_PX: usize = 512;
/// Height of the segmentation input image \[px\] (paper §3.1).
pub const SEG_INPUT_H_PX: usize = 384;
/// Side of a coarse-net input region \[px\] (paper §3.1).
pub const REGION_PX: usize = 128;
/// Coarse cells per region side: `f1` outputs 8×8 per region (paper §3.1).
pub const COARSE_CELLS_PER_REGION: usize = 8;
/// Side of a coarse cell, and of the fine net's input patch \[px\] at 512×384.
pub const COARSE_CELL_PX: usize = REGION_PX / COARSE_CELLS_PER_REGION;
/// Fine cells per coarse cell side: 64×48 fine over 32×24 coarse.
pub const FINE_CELLS_PER_COARSE: usize = 2;
/// Side of a fine cell \[px\] at 512×384.
pub const FINE_CELL_PX: usize = COARSE_CELL_PX / FINE_CELLS_PER_COARSE;
/// The coarse mask: 32×24 cells over the 512×384 image.
pub const COARSE_GRID: GridSize = GridSize {
    width: SEG_INPUT_W_PX / COARSE_CELL_PX,
    height: SEG_INPUT_H_PX / COARSE_CELL_PX,
};
/// The fine mask: 64×48 cells over the 512×384 image (paper §3.1).
pub const FINE_GRID: GridSize = GridSize {
    width: SEG_INPUT_W_PX / FINE_CELL_PX,
    height: SEG_INPUT_H_PX / FINE_CELL_PX,
};

/// The size of a mask grid \[cells\], stored row-major (`index = y·width + x`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct GridSize {
    /// Cells per row.
    pub width: usize,
    /// Rows.
    pub height: usize,
}

impl GridSize {
    /// A grid of `width × height` cells (checked on use).
    pub const fn new(width: usize, height: usize) -> Self {
        Self { width, height }
    }

    /// The number of cells. Errors: a zero side, or more cells than a `u32`
    /// label can count ([`GeomError::OutOfRange`]).
    pub fn cell_count(&self) -> Result<usize, GeomError> {
        if self.width == 0 || self.height == 0 {
            return Err(GeomError::OutOfRange);
        }
        match self.width.checked_mul(self.height) {
            Some(n) if u32::try_from(n).is_ok() => Ok(n),
            _ => Err(GeomError::OutOfRange),
        }
    }
}

/// Which neighbours touch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Connectivity {
    /// Edge neighbours only.
    Four,
    /// Edge and diagonal neighbours.
    Eight,
}

impl Connectivity {
    const FOUR: [(isize, isize); 4] = [(1, 0), (-1, 0), (0, 1), (0, -1)];
    const EIGHT: [(isize, isize); 8] = [
        (1, 0),
        (-1, 0),
        (0, 1),
        (0, -1),
        (1, 1),
        (1, -1),
        (-1, 1),
        (-1, -1),
    ];

    fn offsets(self) -> &'static [(isize, isize)] {
        match self {
            Self::Four => &Self::FOUR,
            Self::Eight => &Self::EIGHT,
        }
    }
}

/// A cell of a grid: column `x`, row `y`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct CellIndex {
    /// Column.
    pub x: usize,
    /// Row.
    pub y: usize,
}

impl CellIndex {
    /// For a coarse cell: its 128×128 region `(rx, ry)` of the 4×3 region
    /// grid and its cell `(lx, ly)` in that region's 8×8 `f1` output.
    pub const fn region(self) -> (CellIndex, CellIndex) {
        (
            CellIndex {
                x: self.x / COARSE_CELLS_PER_REGION,
                y: self.y / COARSE_CELLS_PER_REGION,
            },
            CellIndex {
                x: self.x % COARSE_CELLS_PER_REGION,
                y: self.y % COARSE_CELLS_PER_REGION,
            },
        )
    }
}

/// A square image patch: top-left pixel and side \[px\].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct PatchPx {
    /// Column of the top-left pixel \[px\].
    pub u0_px: usize,
    /// Row of the top-left pixel \[px\].
    pub v0_px: usize,
    /// Side \[px\].
    pub size_px: usize,
}

/// The 16×16 patch of the 512×384 image under a coarse cell: the fine net's
/// input for that cell. Errors: a cell outside [`COARSE_GRID`].
pub fn coarse_patch_px(cell: CellIndex) -> Result<PatchPx, GeomError> {
    if cell.x >= COARSE_GRID.width || cell.y >= COARSE_GRID.height {
        return Err(GeomError::OutOfRange);
    }
    Ok(PatchPx {
        u0_px: cell.x * COARSE_CELL_PX,
        v0_px: cell.y * COARSE_CELL_PX,
        size_px: COARSE_CELL_PX,
    })
}

/// The 2×2 fine cells (row-major) under a coarse cell, where the fine net's
/// output for that cell goes. Errors: a cell outside [`COARSE_GRID`].
pub fn fine_cells_of_coarse(cell: CellIndex) -> Result<[CellIndex; 4], GeomError> {
    coarse_patch_px(cell)?;
    let (x0, y0) = (
        cell.x * FINE_CELLS_PER_COARSE,
        cell.y * FINE_CELLS_PER_COARSE,
    );
    Ok([
        CellIndex { x: x0, y: y0 },
        CellIndex { x: x0 + 1, y: y0 },
        CellIndex { x: x0, y: y0 + 1 },
        CellIndex {
            x: x0 + 1,
            y: y0 + 1,
        },
    ])
}

/// Maps a position in cells of `grid` to pixels of an image
/// `image_w_px × image_h_px` covering the same field of view: cell centre
/// `(x, y)` ↦ `((x + 0.5)·W/w − 0.5, (y + 0.5)·H/h − 0.5)`.
///
/// Errors: zero sizes ([`GeomError::OutOfRange`]), a non-finite position.
///
/// # Example
/// ```
/// # use bb8_core::components::{cells_to_px, FINE_GRID};
/// # use nalgebra::Point2;
/// // Fine cell (0, 0) covers pixels 0..=9 of a 640×480 image: centre 4.5.
/// let p = cells_to_px(Point2::new(0.0, 0.0), FINE_GRID, 640, 480).unwrap();
/// assert_eq!(p, Point2::new(4.5, 4.5));
/// ```
pub fn cells_to_px(
    p_cells: Point2<f64>,
    grid: GridSize,
    image_w_px: usize,
    image_h_px: usize,
) -> Result<Point2<f64>, GeomError> {
    let (sx, sy) = cell_scale(grid, image_w_px, image_h_px)?;
    if !(p_cells.x.is_finite() && p_cells.y.is_finite()) {
        return Err(GeomError::NonFinite);
    }
    Ok(Point2::new(
        (p_cells.x + 0.5) * sx - 0.5,
        (p_cells.y + 0.5) * sy - 0.5,
    ))
}

/// Pixels per cell along u and v.
fn cell_scale(
    grid: GridSize,
    image_w_px: usize,
    image_h_px: usize,
) -> Result<(f64, f64), GeomError> {
    grid.cell_count()?;
    if image_w_px == 0 || image_h_px == 0 {
        return Err(GeomError::OutOfRange);
    }
    Ok((
        image_w_px as f64 / grid.width as f64,
        image_h_px as f64 / grid.height as f64,
    ))
}

/// Binarises a score map: `mask[i] = scores[i] > tau` (paper Eq. 2, 3), and
/// returns the number of active cells. `scores` holds `grid` row-major;
/// `mask` needs at least as many entries (only those are written).
///
/// Errors: `scores.len()` ≠ cell count ([`GeomError::LengthMismatch`]); a
/// short `mask` ([`GeomError::BufferTooSmall`]); a NaN score or a
/// non-finite `tau` ([`GeomError::NonFinite`]); a bad grid. Infinite scores
/// are ordered and allowed.
pub fn threshold<T: Copy + Into<f64>>(
    scores: &[T],
    grid: GridSize,
    tau: f64,
    mask: &mut [bool],
) -> Result<usize, GeomError> {
    let n = grid.cell_count()?;
    if scores.len() != n {
        return Err(GeomError::LengthMismatch {
            obj: n,
            img: scores.len(),
        });
    }
    if mask.len() < n {
        return Err(GeomError::BufferTooSmall {
            needed: n,
            got: mask.len(),
        });
    }
    if !tau.is_finite() {
        return Err(GeomError::NonFinite);
    }
    if scores.iter().any(|&s| s.into().is_nan()) {
        return Err(GeomError::NonFinite);
    }
    let mut active = 0;
    for (m, &s) in mask.iter_mut().zip(scores) {
        *m = s.into() > tau;
        active += usize::from(*m);
    }
    Ok(active)
}

/// An inclusive box of cells.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct CellBox {
    /// First column.
    pub x_min: usize,
    /// First row.
    pub y_min: usize,
    /// Last column (inclusive).
    pub x_max: usize,
    /// Last row (inclusive).
    pub y_max: usize,
}

/// One connected component of a mask.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Component {
    /// Its label in the label buffer (≥ 1).
    pub label: u32,
    /// Number of cells.
    pub cell_count: usize,
    /// Mean cell position \[cells\] (cell centres at integer coordinates).
    pub centroid_cells: Point2<f64>,
    /// Tight box \[cells\].
    pub box_cells: CellBox,
}

impl Component {
    /// The centroid in pixels of an `image_w_px × image_h_px` image over the
    /// grid (see [`cells_to_px`]): the paper's 2D object centre.
    pub fn centroid_px(
        &self,
        grid: GridSize,
        image_w_px: usize,
        image_h_px: usize,
    ) -> Result<Point2<f64>, GeomError> {
        cells_to_px(self.centroid_cells, grid, image_w_px, image_h_px)
    }

    /// The box in pixels: the outer edges of the covered pixels (a cell
    /// column `x` spans u ∈ [x·s − 0.5, (x + 1)·s − 0.5] with pixel centres at
    /// integers), so its width is `(x_max − x_min + 1)·s`.
    pub fn box_px(
        &self,
        grid: GridSize,
        image_w_px: usize,
        image_h_px: usize,
    ) -> Result<Box2, GeomError> {
        let (sx, sy) = cell_scale(grid, image_w_px, image_h_px)?;
        let b = self.box_cells;
        Ok(Box2 {
            u_min: b.x_min as f64 * sx - 0.5,
            v_min: b.y_min as f64 * sy - 0.5,
            u_max: (b.x_max + 1) as f64 * sx - 0.5,
            v_max: (b.y_max + 1) as f64 * sy - 0.5,
        })
    }

    /// A sub-cell box in pixels from the cells' coverage scores (`probs`,
    /// one per grid cell, read as the fraction of the cell the object covers,
    /// which is what the segmentation nets are trained to output): in each
    /// row of the component, its first cell's left edge moves right by the
    /// part of that cell left uncovered and left by the coverage of the cell
    /// before it (not in the component), and likewise for the last cell, the
    /// columns, top and bottom; the box is the outermost edges over all rows
    /// and columns. Each edge is within one cell of [`Self::box_px`]'s.
    ///
    /// Errors: `probs` or `labels` not of the grid's size
    /// ([`GeomError::LengthMismatch`]), a non-finite score, and as
    /// [`Self::box_px`].
    pub fn soft_box_px(
        &self,
        probs: &[f32],
        labels: &[u32],
        grid: GridSize,
        image_w_px: usize,
        image_h_px: usize,
    ) -> Result<Box2, GeomError> {
        let n = grid.cell_count()?;
        if probs.len() != n || labels.len() != n {
            return Err(GeomError::LengthMismatch {
                obj: probs.len(),
                img: labels.len(),
            });
        }
        if probs.iter().any(|p| !p.is_finite()) {
            return Err(GeomError::NonFinite);
        }
        let (sx, sy) = cell_scale(grid, image_w_px, image_h_px)?;
        let at = |x: usize, y: usize| y * grid.width + x;
        let cov = |i: usize| f64::from(probs[i]).clamp(0.0, 1.0);
        let b = self.box_cells;
        let inside = |i: usize| labels[i] == self.label;
        // The outermost soft edges over the lines (rows or columns) `lines`,
        // whose cells `i` within `span` are `at(line, i)`.
        let extent = |lines: core::ops::RangeInclusive<usize>,
                      span: (usize, usize),
                      len: usize,
                      at: &dyn Fn(usize, usize) -> usize| {
            lines
                .filter_map(|l| line_edges(|i| inside(at(l, i)), |i| cov(at(l, i)), span, len))
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), (a, b)| {
                    (lo.min(a), hi.max(b))
                })
        };
        let (lo_u, hi_u) = extent(
            b.y_min..=b.y_max,
            (b.x_min, b.x_max),
            grid.width,
            &|y, x| at(x, y),
        );
        let (lo_v, hi_v) = extent(
            b.x_min..=b.x_max,
            (b.y_min, b.y_max),
            grid.height,
            &|x, y| at(x, y),
        );
        if !(lo_u < hi_u && lo_v < hi_v) {
            // No cell of the label (a component of another buffer), or a
            // box that soft edges turned inside out: the hard box.
            return self.box_px(grid, image_w_px, image_h_px);
        }
        Ok(Box2 {
            u_min: lo_u * sx - 0.5,
            v_min: lo_v * sy - 0.5,
            u_max: hi_u * sx - 0.5,
            v_max: hi_v * sy - 0.5,
        })
    }
}

/// The soft edges \[cells\] of one row or column of a component (see
/// [`Component::soft_box_px`]): `inside(i)` and `cov(i)` for the line's
/// cells `i` in `0..len`, searched within `span` (inclusive); `None` when no
/// cell of the span is inside.
fn line_edges(
    inside: impl Fn(usize) -> bool,
    cov: impl Fn(usize) -> f64,
    span: (usize, usize),
    len: usize,
) -> Option<(f64, f64)> {
    let first = (span.0..=span.1).find(|&i| inside(i))?;
    let last = (span.0..=span.1).rev().find(|&i| inside(i))?;
    let before = if first > 0 { cov(first - 1) } else { 0.0 };
    let after = if last + 1 < len { cov(last + 1) } else { 0.0 };
    Some((
        first as f64 + (1.0 - cov(first)) - before,
        last as f64 + cov(last) + after,
    ))
}

/// The result of [`label_components`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Labelling {
    /// Number of components (labels 1..=count are used).
    pub num_components: u32,
    /// The component with most cells (earliest label on a tie); `None` for
    /// an empty mask.
    pub largest: Option<Component>,
}

/// Labels the connected components of `mask` (`grid`, row-major) into
/// `labels` (0 = background) and returns their count and the largest.
///
/// `labels` and `stack` need at least `w·h` entries each (only those are
/// used), so one pair of 64×48 buffers serves both grids.
///
/// Errors: a bad grid; `mask.len()` ≠ cell count
/// ([`GeomError::LengthMismatch`]); short buffers
/// ([`GeomError::BufferTooSmall`]).
///
/// # Example
/// ```
/// # use bb8_core::components::{label_components, Connectivity, GridSize};
/// let mask = [true, false, false,
///             false, true, true];
/// let (mut labels, mut stack) = ([0u32; 6], [0u32; 6]);
/// let grid = GridSize::new(3, 2);
/// let four = label_components(&mask, grid, Connectivity::Four, &mut labels, &mut stack).unwrap();
/// assert_eq!(four.num_components, 2);
/// assert_eq!(four.largest.unwrap().cell_count, 2);
/// let eight = label_components(&mask, grid, Connectivity::Eight, &mut labels, &mut stack).unwrap();
/// assert_eq!(eight.num_components, 1);
/// ```
pub fn label_components(
    mask: &[bool],
    grid: GridSize,
    connectivity: Connectivity,
    labels: &mut [u32],
    stack: &mut [u32],
) -> Result<Labelling, GeomError> {
    let mut largest: Option<Component> = None;
    let num_components = flood_components(mask, grid, connectivity, labels, stack, |c| {
        if largest.is_none_or(|l| c.cell_count > l.cell_count) {
            largest = Some(c);
        }
    })?;
    Ok(Labelling {
        num_components,
        largest,
    })
}

/// Labels the connected components of `mask` like [`label_components`] and
/// writes the `ranked.len()` largest into `ranked`, most cells first
/// (earliest label first on a tie); returns how many it wrote (fewer when
/// the mask has fewer components). The candidates of a detector that looks
/// past the largest component; `ranked[0]` is [`Labelling::largest`].
///
/// Errors: as [`label_components`].
///
/// # Example
/// ```
/// # use bb8_core::components::{largest_components, Connectivity, GridSize};
/// let mask = [true, false, true, true,
///             false, false, true, false];
/// let (mut labels, mut stack) = ([0u32; 8], [0u32; 8]);
/// let mut ranked = [None; 4];
/// let n = largest_components(&mask, GridSize::new(4, 2), Connectivity::Four,
///                            &mut labels, &mut stack, &mut ranked).unwrap();
/// assert_eq!(n, 2);
/// assert_eq!(ranked[0].unwrap().cell_count, 3);
/// assert_eq!(ranked[1].unwrap().cell_count, 1);
/// ```
pub fn largest_components(
    mask: &[bool],
    grid: GridSize,
    connectivity: Connectivity,
    labels: &mut [u32],
    stack: &mut [u32],
    ranked: &mut [Option<Component>],
) -> Result<usize, GeomError> {
    ranked.fill(None);
    let mut written = 0;
    flood_components(mask, grid, connectivity, labels, stack, |c| {
        // Insertion into the ranked list: after every entry at least as large.
        let Some(at) = ranked
            .iter()
            .position(|r| r.is_none_or(|r| c.cell_count > r.cell_count))
        else {
            return;
        };
        ranked[at..].rotate_right(1);
        ranked[at] = Some(c);
        written = (written + 1).min(ranked.len());
    })?;
    Ok(written)
}

/// The flood fill under [`label_components`] and [`largest_components`]:
/// labels every component of `mask` in raster order of its first cell and
/// hands each to `on_component` once it is complete; returns the count.
fn flood_components(
    mask: &[bool],
    grid: GridSize,
    connectivity: Connectivity,
    labels: &mut [u32],
    stack: &mut [u32],
    mut on_component: impl FnMut(Component),
) -> Result<u32, GeomError> {
    let n = grid.cell_count()?;
    if mask.len() != n {
        return Err(GeomError::LengthMismatch {
            obj: n,
            img: mask.len(),
        });
    }
    for buf_len in [labels.len(), stack.len()] {
        if buf_len < n {
            return Err(GeomError::BufferTooSmall {
                needed: n,
                got: buf_len,
            });
        }
    }
    let labels = &mut labels[..n];
    let stack = &mut stack[..n];
    labels.fill(0);
    let (w, h) = (grid.width, grid.height);
    let offsets = connectivity.offsets();
    let mut count: u32 = 0;
    for seed in 0..n {
        if !mask[seed] || labels[seed] != 0 {
            continue;
        }
        // At most n seeds, and n ≤ u32::MAX (GridSize::cell_count).
        count += 1;
        labels[seed] = count;
        // Cell indices fit u32 for the same reason.
        stack[0] = seed as u32;
        let mut top = 1;
        let (mut cells, mut sum_x, mut sum_y) = (0usize, 0u64, 0u64);
        let mut bx = CellBox {
            x_min: seed % w,
            y_min: seed / w,
            x_max: seed % w,
            y_max: seed / w,
        };
        while top > 0 {
            top -= 1;
            let i = stack[top] as usize;
            let (x, y) = (i % w, i / w);
            cells += 1;
            sum_x += x as u64;
            sum_y += y as u64;
            bx.x_min = bx.x_min.min(x);
            bx.x_max = bx.x_max.max(x);
            bx.y_min = bx.y_min.min(y);
            bx.y_max = bx.y_max.max(y);
            for &(dx, dy) in offsets {
                let (Some(nx), Some(ny)) = (x.checked_add_signed(dx), y.checked_add_signed(dy))
                else {
                    continue;
                };
                if nx >= w || ny >= h {
                    continue;
                }
                let j = ny * w + nx;
                if mask[j] && labels[j] == 0 {
                    labels[j] = count;
                    // Each cell is pushed once (marked on push): top < n.
                    stack[top] = j as u32;
                    top += 1;
                }
            }
        }
        on_component(Component {
            label: count,
            cell_count: cells,
            centroid_cells: Point2::new(sum_x as f64 / cells as f64, sum_y as f64 / cells as f64),
            box_cells: bx,
        });
    }
    Ok(count)
}

/// Writes the cells carrying `label` into `out` in raster order and returns
/// their count (e.g. the active coarse cells of the largest component, to
/// run the fine net on their patches).
///
/// Errors: a bad grid; `labels` shorter than the grid
/// ([`GeomError::BufferTooSmall`]); `out` too short for all of them
/// ([`GeomError::BufferTooSmall`] with the count needed).
pub fn active_cells(
    labels: &[u32],
    grid: GridSize,
    label: u32,
    out: &mut [CellIndex],
) -> Result<usize, GeomError> {
    let labels = grid_slice(labels, grid)?;
    let needed = labels.iter().filter(|&&l| l == label).count();
    if out.len() < needed {
        return Err(GeomError::BufferTooSmall {
            needed,
            got: out.len(),
        });
    }
    let cells = labels
        .iter()
        .enumerate()
        .filter(|(_, &l)| l == label)
        .map(|(i, _)| CellIndex {
            x: i % grid.width,
            y: i / grid.width,
        });
    for (o, c) in out.iter_mut().zip(cells) {
        *o = c;
    }
    Ok(needed)
}

/// Writes the mask of one component (`mask[i] = labels[i] == label`) and
/// returns its cell count: "keep only the largest component".
///
/// Errors: a bad grid; `labels` or `mask` shorter than the grid
/// ([`GeomError::BufferTooSmall`]).
pub fn component_mask(
    labels: &[u32],
    grid: GridSize,
    label: u32,
    mask: &mut [bool],
) -> Result<usize, GeomError> {
    let labels = grid_slice(labels, grid)?;
    if mask.len() < labels.len() {
        return Err(GeomError::BufferTooSmall {
            needed: labels.len(),
            got: mask.len(),
        });
    }
    let mut count = 0;
    for (m, &l) in mask.iter_mut().zip(labels) {
        *m = l == label;
        count += usize::from(*m);
    }
    Ok(count)
}

/// The first `w·h` entries of a label buffer.
fn grid_slice(labels: &[u32], grid: GridSize) -> Result<&[u32], GeomError> {
    let n = grid.cell_count()?;
    labels.get(..n).ok_or(GeomError::BufferTooSmall {
        needed: n,
        got: labels.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Parses a drawing: `#` active, `.` inactive, one string per row.
    fn mask_from<const N: usize>(rows: &[&str]) -> ([bool; N], GridSize) {
        let w = rows[0].len();
        let mut m = [false; N];
        for (y, r) in rows.iter().enumerate() {
            assert_eq!(r.len(), w);
            for (x, c) in r.chars().enumerate() {
                m[y * w + x] = c == '#';
            }
        }
        assert_eq!(w * rows.len(), N);
        (m, GridSize::new(w, rows.len()))
    }

    fn label<const N: usize>(
        mask: &[bool; N],
        g: GridSize,
        c: Connectivity,
    ) -> (Labelling, [u32; N]) {
        let mut labels = [0u32; N];
        let mut stack = [0u32; N];
        let l = label_components(mask, g, c, &mut labels, &mut stack).unwrap();
        (l, labels)
    }

    #[test]
    fn grid_constants_match_the_paper() {
        assert_eq!(COARSE_GRID, GridSize::new(32, 24));
        assert_eq!(FINE_GRID, GridSize::new(64, 48));
        assert_eq!((COARSE_CELL_PX, FINE_CELL_PX), (16, 8));
        // 64×48 fine cells are 10×10 px at 640×480.
        let b = Component {
            label: 1,
            cell_count: 1,
            centroid_cells: Point2::new(3.0, 2.0),
            box_cells: CellBox {
                x_min: 3,
                y_min: 2,
                x_max: 3,
                y_max: 2,
            },
        };
        let bx = b.box_px(FINE_GRID, 640, 480).unwrap();
        assert_eq!((bx.width(), bx.height()), (10.0, 10.0));
        assert_eq!(bx.u_min, 29.5);
        assert_eq!(
            b.centroid_px(FINE_GRID, 640, 480).unwrap(),
            Point2::new(34.5, 24.5)
        );
        assert_eq!(
            b.centroid_px(FINE_GRID, 512, 384).unwrap(),
            Point2::new(27.5, 19.5)
        );
    }

    #[test]
    fn the_soft_box_follows_the_coverage_of_the_edge_cells() {
        // A 5×3 grid, 1 px cells; cells (1..=3, 1) form the component. The
        // first covers 0.5, the last 1.0 with 0.25 over the line into (4, 1);
        // (2, 0) above is 0.375 covered, (2, 2) below nothing.
        let g = GridSize::new(5, 3);
        let mut probs = [0.0f32; 15];
        let mut labels = [0u32; 15];
        for x in 1..=3 {
            labels[5 + x] = 1;
            probs[5 + x] = 1.0;
        }
        probs[6] = 0.5;
        probs[9] = 0.25;
        probs[2] = 0.375;
        let c = Component {
            label: 1,
            cell_count: 3,
            centroid_cells: Point2::new(2.0, 1.0),
            box_cells: CellBox {
                x_min: 1,
                y_min: 1,
                x_max: 3,
                y_max: 1,
            },
        };
        let hard = c.box_px(g, 5, 3).unwrap();
        let soft = c.soft_box_px(&probs, &labels, g, 5, 3).unwrap();
        assert_eq!((hard.u_min, hard.u_max), (0.5, 3.5));
        assert_eq!((soft.u_min, soft.u_max), (1.0, 3.75));
        // Columns 1 and 3 are fully covered and their neighbours empty; column
        // 2 reaches 0.375 into the row above.
        assert_eq!((soft.v_min, soft.v_max), (0.125, 1.5));
        // Wrong sizes and non-finite scores are errors.
        assert!(c.soft_box_px(&probs[..14], &labels, g, 5, 3).is_err());
        probs[7] = f32::NAN;
        assert!(c.soft_box_px(&probs, &labels, g, 5, 3).is_err());
    }

    #[test]
    fn cell_patch_and_region_mapping() {
        let c = CellIndex { x: 17, y: 9 };
        assert_eq!(
            coarse_patch_px(c).unwrap(),
            PatchPx {
                u0_px: 272,
                v0_px: 144,
                size_px: 16
            }
        );
        let (region, local) = c.region();
        assert_eq!(
            (region, local),
            (CellIndex { x: 2, y: 1 }, CellIndex { x: 1, y: 1 })
        );
        // Region 2 starts at 256 px; local cell 1 adds 16 px.
        assert_eq!(region.x * REGION_PX + local.x * COARSE_CELL_PX, 272);
        let fine = fine_cells_of_coarse(c).unwrap();
        assert_eq!(fine[0], CellIndex { x: 34, y: 18 });
        assert_eq!(fine[3], CellIndex { x: 35, y: 19 });
        // The fine cells' pixel spans tile the coarse patch.
        assert_eq!(fine[0].x * FINE_CELL_PX, 272);
        assert_eq!((fine[3].x + 1) * FINE_CELL_PX, 272 + 16);
        // The coarse cell centre and its fine cells' mean agree in pixels.
        let coarse_px = cells_to_px(Point2::new(17.0, 9.0), COARSE_GRID, 512, 384).unwrap();
        let fine_px = cells_to_px(Point2::new(34.5, 18.5), FINE_GRID, 512, 384).unwrap();
        assert_eq!(coarse_px, fine_px);
        assert_eq!(
            coarse_patch_px(CellIndex { x: 32, y: 0 }),
            Err(GeomError::OutOfRange)
        );
        assert_eq!(
            fine_cells_of_coarse(CellIndex { x: 0, y: 24 }),
            Err(GeomError::OutOfRange)
        );
    }

    #[test]
    fn two_blobs_largest_centroid_and_box() {
        let (m, g) = mask_from::<48>(&[
            "##......", "##...###", ".....###", ".....###", "........", "#.......",
        ]);
        let (l, labels) = label(&m, g, Connectivity::Four);
        assert_eq!(l.num_components, 3);
        let big = l.largest.unwrap();
        assert_eq!(big.cell_count, 9);
        assert_eq!(big.label, labels[13]);
        assert_eq!(big.centroid_cells, Point2::new(6.0, 2.0));
        assert_eq!(
            big.box_cells,
            CellBox {
                x_min: 5,
                y_min: 1,
                x_max: 7,
                y_max: 3
            }
        );
        assert_eq!(labels[0], 1);
        assert_eq!(labels[40], 3);
        let mut cells = [CellIndex { x: 0, y: 0 }; 9];
        assert_eq!(active_cells(&labels, g, big.label, &mut cells), Ok(9));
        assert_eq!(cells[0], CellIndex { x: 5, y: 1 });
        assert_eq!(cells[8], CellIndex { x: 7, y: 3 });
        let mut short = [CellIndex { x: 0, y: 0 }; 8];
        assert_eq!(
            active_cells(&labels, g, big.label, &mut short),
            Err(GeomError::BufferTooSmall { needed: 9, got: 8 })
        );
        let mut only = [false; 48];
        assert_eq!(component_mask(&labels, g, big.label, &mut only), Ok(9));
        assert!(only[13] && !only[0] && !only[40]);
    }

    #[test]
    fn ring_is_one_component_with_its_centre_hole() {
        let (m, g) = mask_from::<25>(&["#####", "#...#", "#.#.#", "#...#", "#####"]);
        let (l, labels) = label(&m, g, Connectivity::Four);
        assert_eq!(l.num_components, 2);
        let ring = l.largest.unwrap();
        assert_eq!(ring.cell_count, 16);
        // Symmetric ring: the centroid is the hole's centre, exactly.
        assert_eq!(ring.centroid_cells, Point2::new(2.0, 2.0));
        assert_eq!(labels[12], 2);
        assert_eq!(labels[6], 0);
    }

    #[test]
    fn diagonal_touching_depends_on_connectivity() {
        let (m, g) = mask_from::<16>(&["#...", ".#..", "..#.", "...#"]);
        assert_eq!(label(&m, g, Connectivity::Four).0.num_components, 4);
        let (l, _) = label(&m, g, Connectivity::Eight);
        assert_eq!(l.num_components, 1);
        let c = l.largest.unwrap();
        assert_eq!((c.cell_count, c.centroid_cells), (4, Point2::new(1.5, 1.5)));
        // Ties keep the earliest label.
        let (t, _) = label(&m, g, Connectivity::Four);
        assert_eq!(t.largest.unwrap().label, 1);
    }

    #[test]
    fn empty_and_full_masks() {
        let (l, labels) = label(&[false; 12], GridSize::new(4, 3), Connectivity::Eight);
        assert_eq!((l.num_components, l.largest), (0, None));
        assert!(labels.iter().all(|&x| x == 0));
        let (l, _) = label(&[true; 12], GridSize::new(4, 3), Connectivity::Four);
        let c = l.largest.unwrap();
        assert_eq!((l.num_components, c.cell_count), (1, 12));
        assert_eq!(c.centroid_cells, Point2::new(1.5, 1.0));
    }

    #[test]
    fn labels_are_overwritten_and_longer_buffers_are_fine() {
        let (m, g) = mask_from::<6>(&["#.#", "#.#"]);
        let mut labels = [7u32; 10];
        let mut stack = [0u32; 10];
        let l = label_components(&m, g, Connectivity::Four, &mut labels, &mut stack).unwrap();
        assert_eq!(l.num_components, 2);
        assert_eq!(&labels[..6], &[1, 0, 2, 1, 0, 2]);
        assert_eq!(labels[6], 7); // beyond the grid: untouched
    }

    #[test]
    fn threshold_is_strict_and_counts() {
        let scores = [0.1f32, 0.5, 0.51, 0.9, -1.0, f32::INFINITY];
        let mut mask = [false; 6];
        let n = threshold(&scores, GridSize::new(3, 2), 0.5, &mut mask).unwrap();
        assert_eq!(n, 3);
        assert_eq!(mask, [false, false, true, true, false, true]);
        let scores64 = [0.7f64; 6];
        assert_eq!(
            threshold(&scores64, GridSize::new(2, 3), 0.5, &mut mask),
            Ok(6)
        );
    }

    #[test]
    fn bad_inputs_are_errors() {
        let g = GridSize::new(3, 2);
        let mut mask = [false; 6];
        let nan = [0.0f32, f32::NAN, 0.0, 0.0, 0.0, 0.0];
        assert_eq!(
            threshold(&nan, g, 0.5, &mut mask),
            Err(GeomError::NonFinite)
        );
        let ok = [0.0f32; 6];
        assert_eq!(
            threshold(&ok, g, f64::NAN, &mut mask),
            Err(GeomError::NonFinite)
        );
        assert_eq!(
            threshold(&ok[..5], g, 0.5, &mut mask),
            Err(GeomError::LengthMismatch { obj: 6, img: 5 })
        );
        assert_eq!(
            threshold(&ok, g, 0.5, &mut mask[..4]),
            Err(GeomError::BufferTooSmall { needed: 6, got: 4 })
        );
        assert_eq!(
            threshold(&ok[..0], GridSize::new(0, 2), 0.5, &mut mask),
            Err(GeomError::OutOfRange)
        );
        let mut labels = [0u32; 6];
        let mut stack = [0u32; 5];
        assert_eq!(
            label_components(&mask, g, Connectivity::Four, &mut labels, &mut stack),
            Err(GeomError::BufferTooSmall { needed: 6, got: 5 })
        );
        let mut stack = [0u32; 6];
        assert_eq!(
            label_components(&mask[..5], g, Connectivity::Four, &mut labels, &mut stack),
            Err(GeomError::LengthMismatch { obj: 6, img: 5 })
        );
        assert_eq!(
            label_components(
                &[],
                GridSize::new(3, 0),
                Connectivity::Four,
                &mut labels,
                &mut stack
            ),
            Err(GeomError::OutOfRange)
        );
        assert_eq!(
            GridSize::new(usize::MAX, 2).cell_count(),
            Err(GeomError::OutOfRange)
        );
        assert_eq!(
            cells_to_px(Point2::new(0.0, 0.0), g, 0, 480),
            Err(GeomError::OutOfRange)
        );
        assert_eq!(
            cells_to_px(Point2::new(f64::NAN, 0.0), g, 640, 480),
            Err(GeomError::NonFinite)
        );
        assert_eq!(
            component_mask(&labels[..5], g, 1, &mut mask),
            Err(GeomError::BufferTooSmall { needed: 6, got: 5 })
        );
    }

    /// The full fine grid: a filled disc plus a distant speck; the disc's
    /// centroid is its centre exactly (the disc is symmetric about it).
    #[test]
    fn fine_grid_disc_centroid() {
        const N: usize = 64 * 48;
        let mut scores = [0.0f32; N];
        let (cx, cy, r) = (20.0, 30.0, 9.0);
        for y in 0..48 {
            for x in 0..64 {
                let d2 = (x as f64 - cx) * (x as f64 - cx) + (y as f64 - cy) * (y as f64 - cy);
                if d2 <= r * r {
                    scores[y * 64 + x] = 0.9;
                }
            }
        }
        scores[5 * 64 + 60] = 0.8;
        let mut mask = [false; N];
        threshold(&scores, FINE_GRID, 0.5, &mut mask).unwrap();
        let (l, _) = label(&mask, FINE_GRID, Connectivity::Eight);
        assert_eq!(l.num_components, 2);
        let disc = l.largest.unwrap();
        assert_eq!(disc.centroid_cells, Point2::new(20.0, 30.0));
        assert_eq!(
            disc.box_cells,
            CellBox {
                x_min: 11,
                y_min: 21,
                x_max: 29,
                y_max: 39
            }
        );
        // 253 lattice points lie in a disc of radius 9 (Gauss circle count).
        assert_eq!(disc.cell_count, 253);
    }

    #[test]
    fn ranked_components_are_largest_first_with_ties_in_label_order() {
        let (m, g) = mask_from::<24>(&["##.#.#", "##....", "...##.", "#....."]);
        let (l, _) = label(&m, g, Connectivity::Four);
        let (mut labels, mut stack) = ([0u32; 24], [0u32; 24]);
        let mut ranked = [None; 3];
        let n = largest_components(
            &m,
            g,
            Connectivity::Four,
            &mut labels,
            &mut stack,
            &mut ranked,
        )
        .unwrap();
        assert_eq!(n, 3);
        let r = ranked.map(|c| c.map(|c| (c.label, c.cell_count)).unwrap());
        // Labels in raster order: 1 (4 cells), 2 (1), 3 (1), 4 (2), 5 (1).
        assert_eq!(r, [(1, 4), (4, 2), (2, 1)]);
        assert_eq!(ranked[0], l.largest);
        // More room than components: the rest stays empty.
        let mut roomy = [None; 8];
        let n = largest_components(
            &m,
            g,
            Connectivity::Four,
            &mut labels,
            &mut stack,
            &mut roomy,
        )
        .unwrap();
        assert_eq!((n, l.num_components), (5, 5));
        assert!(roomy[5..].iter().all(Option::is_none));
        let sizes = roomy.map(|c| c.map_or(0, |c| c.cell_count));
        assert_eq!(sizes, [4, 2, 1, 1, 1, 0, 0, 0]);
        // No room, and an empty mask.
        let none = largest_components(&m, g, Connectivity::Four, &mut labels, &mut stack, &mut [])
            .unwrap();
        assert_eq!(none, 0);
        let empty = [false; 24];
        let n = largest_components(
            &empty,
            g,
            Connectivity::Four,
            &mut labels,
            &mut stack,
            &mut ranked,
        )
        .unwrap();
        assert_eq!(n, 0);
        assert!(ranked.iter().all(Option::is_none));
    }

    proptest::proptest! {
        /// The first ranked component is the largest, sizes never increase,
        /// and every component's cells carry its label.
        #[test]
        fn ranked_components_agree_with_the_labelling(bits in proptest::collection::vec(proptest::bool::ANY, 48)) {
            let g = GridSize::new(8, 6);
            let (mut labels, mut stack) = ([0u32; 48], [0u32; 48]);
            let l = label_components(&bits, g, Connectivity::Eight, &mut labels, &mut stack).unwrap();
            let mut ranked = [None; 4];
            let n = largest_components(&bits, g, Connectivity::Eight, &mut labels, &mut stack, &mut ranked).unwrap();
            proptest::prop_assert_eq!(n, (l.num_components as usize).min(4));
            proptest::prop_assert_eq!(ranked[0], l.largest);
            for pair in ranked[..n].windows(2) {
                proptest::prop_assert!(pair[0].unwrap().cell_count >= pair[1].unwrap().cell_count);
            }
            for c in ranked[..n].iter().flatten() {
                let cells = labels.iter().filter(|&&x| x == c.label).count();
                proptest::prop_assert_eq!(cells, c.cell_count);
            }
        }
    }
}
