//! The live panel's camera images as a saved recording logs them (JPEG), kept in an anonymous
//! temporary file rather than in memory: a long session holds an index entry per frame, and
//! "Save" reads the images back one at a time.

use crate::record::RecordedImage;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom, Write};

/// Where one frame's image lies.
#[derive(Debug)]
enum Entry {
    /// The frame had no camera image.
    None,
    /// JPEG bytes at `offset..offset + len` of the file.
    Jpeg {
        offset: u64,
        len: u64,
        width: u32,
        height: u32,
    },
    /// A raw image (recordings without JPEG), kept as it is.
    Raw(RecordedImage),
}

/// The images of the frames so far, in frame order.
#[derive(Debug)]
pub struct ImageSpool {
    file: File,
    end: u64,
    entries: Vec<Entry>,
}

impl ImageSpool {
    /// An empty spool in a new anonymous temporary file (gone when the spool is dropped).
    pub fn new() -> std::io::Result<Self> {
        Ok(Self {
            file: tempfile::tempfile()?,
            end: 0,
            entries: Vec::new(),
        })
    }

    /// Appends the next frame's image (`None` for a frame without one).
    pub fn push(&mut self, image: Option<RecordedImage>) -> std::io::Result<()> {
        let entry = match image {
            None => Entry::None,
            Some(RecordedImage::Jpeg {
                bytes,
                width,
                height,
            }) => {
                self.file.seek(SeekFrom::Start(self.end))?;
                self.file.write_all(&bytes)?;
                let offset = self.end;
                self.end += bytes.len() as u64;
                Entry::Jpeg {
                    offset,
                    len: bytes.len() as u64,
                    width,
                    height,
                }
            }
            Some(raw) => Entry::Raw(raw),
        };
        self.entries.push(entry);
        Ok(())
    }

    /// Frames so far.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// Whether no frame has been added.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// Frame `i`'s image, read back (`None` for a frame without one or past the end).
    pub fn get(&mut self, i: usize) -> std::io::Result<Option<RecordedImage>> {
        match self.entries.get(i) {
            None | Some(Entry::None) => Ok(None),
            Some(Entry::Raw(img)) => Ok(Some(img.clone())),
            Some(&Entry::Jpeg {
                offset,
                len,
                width,
                height,
            }) => {
                let mut bytes = vec![0u8; len as usize];
                self.file.seek(SeekFrom::Start(offset))?;
                self.file.read_exact(&mut bytes)?;
                Ok(Some(RecordedImage::Jpeg {
                    bytes,
                    width,
                    height,
                }))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn images_come_back_as_they_went_in() {
        let jpeg = |n: u8, w: u32| RecordedImage::Jpeg {
            bytes: (0..200u32).map(|k| (k as u8).wrapping_mul(n)).collect(),
            width: w,
            height: 2 * w,
        };
        let mut spool = ImageSpool::new().unwrap();
        let sent = [
            Some(jpeg(3, 10)),
            None,
            Some(jpeg(7, 20)),
            Some(jpeg(11, 5)),
        ];
        for image in &sent {
            spool.push(image.clone()).unwrap();
        }
        assert_eq!(spool.len(), 4);
        // In any order, more than once.
        for i in [3, 0, 1, 2, 3, 0] {
            assert_eq!(spool.get(i).unwrap(), sent[i], "frame {i}");
        }
        assert_eq!(spool.get(9).unwrap(), None);
        spool.push(Some(jpeg(5, 8))).unwrap();
        assert_eq!(spool.get(4).unwrap(), Some(jpeg(5, 8)));
        assert_eq!(spool.get(2).unwrap(), sent[2]);
    }
}
