//! Closed sets of config and CLI values, each value's name written once.
//!
//! [`named_enum!`](crate::named_enum) declares the enum and gives every
//! variant its name in all the places that spell it: serde (config files,
//! JSON), clap (`--help`, argument parsing), `name()`, `Display` and
//! `FromStr` (whose error lists the names).

/// Declares `enum $name { Variant = "name", … }` with serde, clap and text
/// forms that all use the given names (see the module doc). The calling crate
/// depends on `serde` and `clap`. `$what` names the set in `FromStr` errors.
#[macro_export]
macro_rules! named_enum {
    (
        $(#[$meta:meta])*
        $vis:vis enum $name:ident ($what:literal) {
            $( $(#[$vmeta:meta])* $variant:ident = $text:literal ),+ $(,)?
        }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize, clap::ValueEnum)]
        $vis enum $name {
            $( $(#[$vmeta])* #[serde(rename = $text)] #[value(name = $text)] $variant ),+
        }

        impl $name {
            /// Every value, in declaration order.
            pub const ALL: &'static [$name] = &[$($name::$variant),+];

            /// The name configs, the CLI and JSON use.
            pub fn name(self) -> &'static str {
                match self {
                    $($name::$variant => $text),+
                }
            }
        }

        impl ::std::fmt::Display for $name {
            fn fmt(&self, f: &mut ::std::fmt::Formatter<'_>) -> ::std::fmt::Result {
                f.pad(self.name())
            }
        }

        impl ::std::str::FromStr for $name {
            type Err = String;
            fn from_str(s: &str) -> ::std::result::Result<$name, String> {
                match s {
                    $($text => Ok($name::$variant),)+
                    other => Err(format!("unknown {} {other:?}: expected {}", $what, [$($text),+].join(", "))),
                }
            }
        }
    };
}

#[cfg(test)]
mod tests {
    crate::named_enum! {
        /// A test set.
        #[derive(Default)]
        enum Colour ("colour") {
            /// The first.
            #[default]
            DarkRed = "dark-red",
            Blue = "blue",
        }
    }

    #[test]
    fn every_form_uses_the_one_name() {
        use clap::ValueEnum;
        for c in Colour::ALL {
            assert_eq!(c.to_string(), c.name());
            assert_eq!(c.name().parse::<Colour>().unwrap(), *c);
            assert_eq!(serde_json::to_string(c).unwrap(), format!("\"{}\"", c.name()));
            assert_eq!(serde_json::from_str::<Colour>(&format!("\"{}\"", c.name())).unwrap(), *c);
            assert_eq!(c.to_possible_value().unwrap().get_name(), c.name());
        }
        assert_eq!(Colour::default(), Colour::DarkRed);
        assert_eq!("green".parse::<Colour>().unwrap_err(), "unknown colour \"green\": expected dark-red, blue");
        assert!(serde_json::from_str::<Colour>("\"DarkRed\"").is_err());
    }
}
