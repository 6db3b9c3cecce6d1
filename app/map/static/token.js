// The token form (#token-dialog) and the token's state in the header (#token-state). The token itself,
// where it is kept and the calls that carry it are api.js's.

import { ApiError } from './api.js';

const $ = (id) => document.getElementById(id);

/**
 * Open the token form; resolves with the token typed in, rejects (ApiError 401 'no token given') when the
 * form is closed without one. Escape is refused while a token is needed, but the browser closes a modal
 * dialog anyway on a second Escape without a user gesture in between: the promise settles on 'close', so
 * nothing waits for a token forever.
 */
export function tokenPrompt(reason) {
  return new Promise((resolve, reject) => {
    const dlg = $('token-dialog'), form = $('token-form'), input = $('token-input');
    $('token-reason').textContent = reason;
    input.value = '';
    let given = null;
    const onSubmit = (e) => {
      e.preventDefault();
      const t = input.value.trim();
      if (!t) return;
      given = t;
      dlg.close();
    };
    const onCancel = (e) => e.preventDefault(); // a token is needed (every Escape, not only the first)
    const onClose = () => {
      form.removeEventListener('submit', onSubmit);
      dlg.removeEventListener('cancel', onCancel);
      dlg.removeEventListener('close', onClose);
      if (given) resolve(given);
      else reject(new ApiError(401, 'no token given'));
    };
    form.addEventListener('submit', onSubmit);
    dlg.addEventListener('cancel', onCancel);
    dlg.addEventListener('close', onClose);
    if (!dlg.open) dlg.showModal();
    input.focus();
  });
}

/** A token from a fragment opened while the form is open is used as if typed in; false: the form is closed. */
export function submitTokenForm(token) {
  const dlg = $('token-dialog');
  if (!dlg.open) return false;
  $('token-input').value = token;
  $('token-form').requestSubmit();
  return true;
}

export function showTokenState(token, role) {
  $('token-state').textContent = token ? `token set${role ? ` (${role})` : ''}` : 'no token';
}
