//! ASC's dates: `Wed Dec 23 03:40:01.123 2026` (also `03:40:01 pm`, and the
//! German month names CANoe writes under a German locale).

use time::{Date, Month, PrimitiveDateTime, Time};

const MONTHS: [(&str, Month); 16] = [
    ("jan", Month::January),
    ("feb", Month::February),
    ("mar", Month::March),
    ("mär", Month::March),
    ("apr", Month::April),
    ("may", Month::May),
    ("mai", Month::May),
    ("jun", Month::June),
    ("jul", Month::July),
    ("aug", Month::August),
    ("sep", Month::September),
    ("oct", Month::October),
    ("okt", Month::October),
    ("nov", Month::November),
    ("dec", Month::December),
    ("dez", Month::December),
];

const WEEKDAYS: [&str; 7] = ["Mon", "Tue", "Wed", "Thu", "Fri", "Sat", "Sun"];
const MONTH_NAMES: [&str; 12] = ["Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct", "Nov", "Dec"];

fn month(s: &str) -> Option<Month> {
    let s = s.to_lowercase();
    MONTHS.iter().find(|(n, _)| s.starts_with(n)).map(|(_, m)| *m)
}

/// Nanoseconds since the epoch of an ASC date, read as UTC.
///
/// # Errors
/// A text that is not `[weekday] month day HH:MM:SS[.fff] [am|pm] year`.
pub fn parse_date(text: &str) -> Result<u128, String> {
    let bad = || format!("date '{}' is not 'Wed Dec 23 03:40:01.123 2026'", crate::shown(text));
    let mut t: Vec<&str> = text.split_whitespace().collect();
    if t.first().is_some_and(|w| month(w).is_none() && w.chars().all(char::is_alphabetic)) {
        t.remove(0);
    }
    let (m, day, clock, rest) = match t.as_slice() {
        [m, d, c, rest @ ..] => (month(m).ok_or_else(bad)?, d.parse::<u8>().map_err(|_| bad())?, *c, rest),
        _ => return Err(bad()),
    };
    let (pm, year) = match rest {
        [y] => (None, y),
        [ap, y] if ap.eq_ignore_ascii_case("am") => (Some(false), y),
        [ap, y] if ap.eq_ignore_ascii_case("pm") => (Some(true), y),
        _ => return Err(bad()),
    };
    let year: i32 = year.parse().map_err(|_| bad())?;
    let (hms, frac) = clock.split_once('.').unwrap_or((clock, ""));
    let parts: Vec<u8> = hms.split(':').map(str::parse).collect::<Result<_, _>>().map_err(|_| bad())?;
    let [mut h, min, s] = parts.as_slice() else { return Err(bad()) };
    if let Some(pm) = pm {
        if !(1..=12).contains(&h) {
            return Err(bad());
        }
        h = h % 12 + if pm { 12 } else { 0 };
    }
    if frac.len() > 9 || !frac.bytes().all(|c| c.is_ascii_digit()) {
        return Err(bad());
    }
    // A fraction as strptime's %f reads it: ".5" is half a second.
    let nanos: u32 =
        if frac.is_empty() { 0 } else { frac.parse::<u32>().map_err(|_| bad())? * 10_u32.pow(9 - frac.len() as u32) };
    let date = Date::from_calendar_date(year, m, day).map_err(|_| bad())?;
    let clock = Time::from_hms_nano(h, *min, *s, nanos).map_err(|_| bad())?;
    let at = PrimitiveDateTime::new(date, clock).assume_utc();
    u128::try_from(at.unix_timestamp_nanos()).map_err(|_| format!("date '{}' is before 1970", crate::shown(text)))
}

/// The ASC date of a time (UTC, milliseconds, rounded down), as CANoe
/// writes it.
#[must_use]
pub fn format_date(ns: u128) -> String {
    let at = i128::try_from(ns)
        .ok()
        .and_then(|n| time::OffsetDateTime::from_unix_timestamp_nanos(n).ok())
        .unwrap_or(time::OffsetDateTime::UNIX_EPOCH);
    let wd = WEEKDAYS[usize::from(at.weekday().number_days_from_monday())];
    let mon = MONTH_NAMES[usize::from(u8::from(at.month()) - 1)];
    format!(
        "{wd} {mon} {:02} {:02}:{:02}:{:02}.{:03} {}",
        at.day(),
        at.hour(),
        at.minute(),
        at.second(),
        at.millisecond(),
        at.year()
    )
}
