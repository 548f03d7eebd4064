//! The contract's integer codes, each declared once with [`codes!`](crate::codes!):
//! its constant, its name and its meaning. The constants, `name()`, `ALL`, the
//! Python and C mirrors and `docs/contract.md` all come from these declarations, so
//! a code added here reaches every mirror at the next `maglev contract write`, and
//! the staleness test of [`crate::generate`] fails until it does.

/// One code of a table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Code {
    /// Its value.
    pub value: u32,
    /// The Rust constant's name (`SERVICE_START`).
    pub ident: &'static str,
    /// Its name as printed and recorded (`service_start`).
    pub name: &'static str,
    /// Its meaning: the constant's doc comment.
    pub meaning: &'static str,
}

/// A table of codes: one module declared with [`codes!`](crate::codes!).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CodeTable {
    /// Title of the group in the mirrors and the contract document.
    pub title: &'static str,
    /// Prefix of the mirrors' constant names (`EVENT` → `EVENT_SERVICE_START`).
    pub prefix: &'static str,
    /// Name of a value that is not in the table.
    pub unknown: &'static str,
    /// The codes, in declaration order.
    pub codes: &'static [Code],
}

impl CodeTable {
    /// The code of `value`, if the table has it.
    pub fn get(&self, value: u32) -> Option<&'static Code> {
        self.codes.iter().find(|c| c.value == value)
    }

    /// The code called `name`, if the table has it.
    pub fn by_name(&self, name: &str) -> Option<&'static Code> {
        self.codes.iter().find(|c| c.name == name)
    }
}

/// The whitespace-joined, trimmed text of doc-comment lines (a `const fn` cannot
/// trim, so [`Code::meaning`] keeps the raw lines; this is what the mirrors print).
pub fn meaning_line(raw: &str) -> String {
    raw.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// Declares a module of `u32` codes, each once: `IDENT = value => "name"`, with its
/// doc comment as its meaning. The module gets the constants, `name(code)` (the
/// table's `unknown` name for any other value), `ALL` and `TABLE`
/// ([`CodeTable`](crate::codes::CodeTable)).
#[macro_export]
macro_rules! codes {
    (
        $(#[doc = $mdoc:literal])*
        pub mod $module:ident {
            title = $title:literal, prefix = $prefix:literal, unknown = $unknown:literal;
            $(
                $(#[doc = $doc:literal])+
                $ident:ident = $value:expr => $name:literal;
            )+
        }
    ) => {
        $(#[doc = $mdoc])*
        pub mod $module {
            $(
                $(#[doc = $doc])+
                pub const $ident: u32 = $value;
            )+

            /// Name of a code (the table's `unknown` name for any other value).
            pub const fn name(code: u32) -> &'static str {
                $(
                    if code == $ident {
                        return $name;
                    }
                )+
                $unknown
            }

            /// Every code, in declaration order.
            pub const ALL: &[u32] = &[$($ident),+];

            /// The table: every code with its name and meaning.
            pub const TABLE: $crate::codes::CodeTable = $crate::codes::CodeTable {
                title: $title,
                prefix: $prefix,
                unknown: $unknown,
                codes: &[$(
                    $crate::codes::Code {
                        value: $ident,
                        ident: stringify!($ident),
                        name: $name,
                        meaning: concat!($($doc, "\n"),+),
                    }
                ),+],
            };
        }
    };
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeSet;

    #[test]
    fn every_table_has_distinct_values_names_and_a_meaning() {
        for t in crate::CODE_TABLES {
            let values: BTreeSet<u32> = t.codes.iter().map(|c| c.value).collect();
            let names: BTreeSet<&str> = t.codes.iter().map(|c| c.name).collect();
            assert_eq!(values.len(), t.codes.len(), "{}: a value twice", t.title);
            assert_eq!(names.len(), t.codes.len(), "{}: a name twice", t.title);
            assert!(!names.contains(t.unknown), "{}: unknown is a name", t.title);
            for c in t.codes {
                assert!(!super::meaning_line(c.meaning).is_empty(), "{}", c.ident);
            }
        }
    }

    #[test]
    fn name_and_table_agree() {
        use crate::event_kind;
        for c in event_kind::TABLE.codes {
            assert_eq!(event_kind::name(c.value), c.name);
        }
        assert_eq!(event_kind::name(9999), "unknown");
        assert_eq!(event_kind::ALL.len(), event_kind::TABLE.codes.len());
        assert_eq!(
            event_kind::TABLE
                .by_name("controller_bridged")
                .map(|c| c.value),
            Some(event_kind::CONTROLLER_BRIDGED)
        );
    }
}
