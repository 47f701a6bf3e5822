//! The one-time code: what a phone on the same network must show before
//! setup answers it. Printed in the terminal and shown on the bedside
//! display (a page asked for from the device itself), never sent to
//! anyone else; spent once setup is done.

/// Six digits, as a phone's keypad takes them.
const DIGITS: usize = 6;

#[derive(Debug)]
pub struct Code {
    code: String,
    spent: bool,
}

impl Code {
    /// A fresh code from the system's random source.
    pub fn new() -> Result<Code, getrandom::Error> {
        let mut b = [0u8; DIGITS];
        getrandom::fill(&mut b)?;
        // Byte values below 250 fall evenly on the ten digits; the six
        // above are drawn again.
        let mut code = String::with_capacity(DIGITS);
        for mut x in b {
            while x >= 250 {
                let mut one = [0u8; 1];
                getrandom::fill(&mut one)?;
                x = one[0];
            }
            code.push(char::from(b'0' + x % 10));
        }
        Ok(Code { code, spent: false })
    }

    #[cfg(test)]
    pub fn of(code: &str) -> Code {
        Code {
            code: code.to_owned(),
            spent: false,
        }
    }

    /// What the display shows.
    pub fn shown(&self) -> &str {
        &self.code
    }

    /// Whether `given` is the code (spaces ignored, as people type it),
    /// compared in constant time; never once spent.
    pub fn admits(&self, given: &str) -> bool {
        let given: Vec<u8> = given.bytes().filter(|b| !b.is_ascii_whitespace()).collect();
        if self.spent || given.len() != self.code.len() {
            return false;
        }
        given
            .iter()
            .zip(self.code.as_bytes())
            .fold(0u8, |acc, (a, b)| acc | (a ^ b))
            == 0
    }

    /// Setup is done: the code opens nothing any more.
    pub fn spend(&mut self) {
        self.spent = true;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_code_is_six_digits_admits_itself_once_spent_nothing() {
        let a = Code::new().unwrap();
        assert_eq!(a.shown().len(), 6);
        assert!(a.shown().bytes().all(|b| b.is_ascii_digit()));
        let codes: std::collections::HashSet<String> = (0..20)
            .map(|_| Code::new().unwrap().shown().to_owned())
            .collect();
        assert!(codes.len() > 15, "fresh codes: {codes:?}");
        let mut c = Code::of("042917");
        assert!(c.admits("042917") && c.admits("042 917"));
        for wrong in ["", "04291", "0429170", "142917", "abcdef"] {
            assert!(!c.admits(wrong), "{wrong:?}");
        }
        c.spend();
        assert!(!c.admits("042917"));
    }
}
